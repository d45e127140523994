"""The dataset contract: one schema for robot (TD) and human (HD) demonstrations, so they merge.

Feature keys
- ``observation.images.agentview``, ``observation.images.wrist``: policy RGB, 84x84 video.
- ``observation.images.<rig camera>``: reconstruction RGB (the labeller segments by colour).
- ``observation.depth.<rig camera>``: reconstruction depth, LeRobot native depth video
  (``info.is_depth_map``), metres in; read back in the unit ``depth_output_unit`` (mm default).
- ``observation.state`` float32[10]: tool position (m) + 6D rotation + finger opening (m).
- ``action`` float32[10]: target position (m) + 6D rotation + gripper command (-1 open, +1 close).
- ``observation.environment_state`` float32[9 * objects] (low-dim policies): per moving object,
  world position (m) + 6D rotation (:data:`OBJECT_POSE_NAMES`).
- ``audit.*``: ground truth and provenance, never read by a policy (no ``observation.`` /
  ``action`` prefix): ``audit.true_state`` [10], ``audit.commanded_action`` [10],
  ``audit.embodiment`` (0 panda, 1 iiwa), ``audit.role`` (0 td, 1 hd),
  ``audit.state_source`` (0 simulator proprioception, 1 ground-truth placeholder, 2 estimated
  by the labeller), ``audit.source_episode`` (demo index in the source file).

Calibration lives in each camera feature's ``info["calibration"]`` (it survives LeRobot's
load, aggregation and merging; the top level of ``info.json`` does not): ``K`` (3x3),
``camera_to_world`` (4x4, OpenCV axes) for world-mounted cameras, ``camera_to_tool`` for the
gripper-mounted wrist camera, ``height``/``width`` in pixels.

This module is a leaf (numpy and the standard library only): the labeller, the mixer
and the Hub code read datasets through it without the simulator. The simulator side builds
its feature specs from it in :mod:`lerobot_precise_labels.conversion.schema`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

ROBOT_TYPE = "panda_gripper"  # the tool is the embodiment that TD and HD share
# LeRobot's own keys (lerobot.utils.constants OBS_STATE, ACTION, OBS_ENV_STATE, OBS_IMAGES), spelled
# out because importing that module imports torch (seconds and ~300 MB in every simulator
# worker); tests/test_contract.py fails if LeRobot renames them
STATE_KEY = "observation.state"
ACTION_KEY = "action"
ENVIRONMENT_STATE_KEY = "observation.environment_state"  # the task objects' poses, for low-dim policies
IMAGES_PREFIX = "observation.images"
STATE_NAMES = ["x_m", "y_m", "z_m", "r6d_0", "r6d_1", "r6d_2", "r6d_3", "r6d_4", "r6d_5", "opening_m"]
ACTION_NAMES = ["x_m", "y_m", "z_m", "r6d_0", "r6d_1", "r6d_2", "r6d_3", "r6d_4", "r6d_5", "gripper"]
STATE_DIM, ACTION_DIM = len(STATE_NAMES), len(ACTION_NAMES)
# One object's entries in observation.environment_state. 6D rotation, not a quaternion: the
# quaternion of a yaw-only object, sign-fixed to w >= 0, flips qz from +1 to -1 across yaw
# +-180 deg (7 of square's 50 TD scenes lie within 23 deg of it), and a grasp yaw is a function
# of cos/sin of the yaw, which the 6D columns hold directly.
OBJECT_POSE_NAMES = ("x_m", "y_m", "z_m", "r6d_0", "r6d_1", "r6d_2", "r6d_3", "r6d_4", "r6d_5")
OBJECT_POSE_DIM = len(OBJECT_POSE_NAMES)
POLICY_CAMERAS: tuple[str, ...] = ("agentview", "wrist")  # the views a policy sees, in TD and HD alike
EMBODIMENT_CODES = {"panda": 0, "iiwa": 1}
ROLE_CODES = {"td": 0, "hd": 1}
STATE_SOURCE_CODES = {"proprioception": 0, "ground_truth_placeholder": 1, "estimated": 2}
AUDIT_TRUE_STATE = "audit.true_state"
AUDIT_COMMANDED_ACTION = "audit.commanded_action"
RAW_STATE = "label.raw_state"  # written by `label`: the tracker's pose + opening before the temporal smoothers
# the per-frame quality columns `label` adds: name -> (dtype, what it means)
QUALITY_FEATURES = {
    "label.fitness": ("float32", "fraction of the tool's points explained by the fitted model"),
    "label.rmse_m": ("float32", "RMS distance of the explained points to the model (m)"),
    "label.num_points": ("int64", "tool points fused from all cameras"),
    "label.reinitialised": ("int64", "1 if global registration ran on this frame"),
    "label.flagged": ("int64", "1 if no trustworthy fit: the label repeats the nearest good frame"),
}

# files this package writes beside LeRobot's meta/
SIDECAR = "meta/precise_labels.json"  # provenance: source, role, robot, rig, labelling record
LABEL_SUMMARY = "meta/label_summary.json"  # per-episode tracking quality (written by `label`)
ACCURACY_FILE = "meta/label_accuracy.json"  # label errors against the truth (written by `eval-labels`)


# -- the robots' controllers -------------------------------------------------------------------
# Every scene is controlled at this rate: one action per frame, so it is also the datasets' fps.
CONTROL_FREQ_HZ = 20


@dataclass(frozen=True)
class ControllerGains:
    """What a robot's absolute OSC_POSE arm controller does with a setpoint: a PD law on a
    unit-mass task space, the setpoint held for one control period."""

    kp: float  # stiffness (1/s^2), the same for position and orientation
    damping_ratio: float  # kd = 2 * damping_ratio * sqrt(kp)
    control_freq_hz: float = float(CONTROL_FREQ_HZ)

    @property
    def kd(self) -> float:
        return 2.0 * self.damping_ratio * float(np.sqrt(self.kp))


# Each supported arm's controller as the rollout env configures it (robosuite 1.5.2's default
# composite controller configs; tests/test_actions.py checks this table against robosuite's).
# Data here, so the default action rule reads them without loading the simulator.
CONTROLLER_GAINS: dict[str, ControllerGains] = {
    "iiwa": ControllerGains(kp=150.0, damping_ratio=1.0),
    "panda": ControllerGains(kp=150.0, damping_ratio=1.0),
}


def controller_gains(robot: str) -> ControllerGains:
    """``robot``'s arm controller gains (:data:`CONTROLLER_GAINS`), or a KeyError naming the choices."""
    key = robot.strip().lower()
    if key not in CONTROLLER_GAINS:
        raise KeyError(f"no controller gains for robot {robot!r}; known: {', '.join(CONTROLLER_GAINS)} "
                       "(or give --labeller.action.kp, .damping_ratio and .control_freq_hz)")
    return CONTROLLER_GAINS[key]


def rgb_key(camera: str) -> str:
    return f"{IMAGES_PREFIX}.{camera}"


def depth_key(camera: str) -> str:
    return f"observation.depth.{camera}"


def environment_state_names(bodies: tuple[str, ...]) -> list[str]:
    """``observation.environment_state``'s names for these object bodies, in order."""
    return [f"{body}.{c}" for body in bodies for c in OBJECT_POSE_NAMES]


# the layout written before the 6D object state (converter of 2026-12-15 and older): a quaternion
_OLD_OBJECT_POSE_NAMES = ("x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")


class DatasetLayoutError(ValueError):
    """A dataset whose feature layout this version cannot use (it says how to fix it)."""


def feature_names(feature: dict) -> list[str]:
    """A feature's ``names`` as a flat list (LeRobot writes a list, or ``{"axes": [...]}``)."""
    names = feature.get("names")
    return list(names.get("axes", names)) if isinstance(names, dict) else list(names or [])


def check_environment_state(features: dict, where: Path | str) -> None:
    """Refuse an ``observation.environment_state`` that is not :data:`OBJECT_POSE_NAMES` per object.

    A dataset converted before the 6D object state stores 7 values per object (position +
    quaternion); a policy trained on it would see a different input than the rollout env gives
    (LeRobot only reports a shape mismatch, deep in training)."""
    feature = features.get(ENVIRONMENT_STATE_KEY)
    if feature is None:
        return
    names = feature_names(feature)
    shape = tuple(feature.get("shape", ()))
    suffixes = [n.rsplit(".", 1)[-1] for n in names]
    if suffixes and len(suffixes) % len(_OLD_OBJECT_POSE_NAMES) == 0 and all(
            s == _OLD_OBJECT_POSE_NAMES[i % len(_OLD_OBJECT_POSE_NAMES)] for i, s in enumerate(suffixes)):
        raise DatasetLayoutError(
            f"{where}: {ENVIRONMENT_STATE_KEY} stores {len(_OLD_OBJECT_POSE_NAMES)} values per object "
            f"(position + quaternion, written by an older converter); this version stores "
            f"{OBJECT_POSE_DIM} (position + 6D rotation): re-convert the source with "
            f"`lerobot-precise-labels convert`")
    if len(shape) != 1 or shape[0] % OBJECT_POSE_DIM or (names and len(names) != shape[0]) or (
            suffixes and any(s != OBJECT_POSE_NAMES[i % OBJECT_POSE_DIM] for i, s in enumerate(suffixes))):
        raise DatasetLayoutError(
            f"{where}: {ENVIRONMENT_STATE_KEY} has shape {list(shape)} and names {names[:OBJECT_POSE_DIM]}..., "
            f"expected {OBJECT_POSE_DIM} values per object named <body>.{'/'.join(OBJECT_POSE_NAMES)}")


@dataclass
class Sidecar:
    """:data:`SIDECAR`, the provenance this package records beside LeRobot's meta: written by
    ``convert`` (source, role, robot, scene, encoders), extended by ``label`` (``labelling``:
    method, labeller and action-rule settings, self-calibration) and by ``mix`` (``mix``: seed,
    counts, and each source's own record). Read with :func:`read_sidecar`, written with
    :func:`write_sidecar`; keys of a newer version are kept in ``extra`` and written back."""

    repo_id: str | None = None
    role: str | None = None  # "td" | "hd" (a mix has none: its sources have)
    robot: str | None = None  # the arm that demonstrated ("panda", "iiwa")
    task: str | None = None
    instruction: str | None = None
    labelled: bool = False
    converter_version: int | None = None
    source_file: str | None = None
    source_sha256: str | None = None
    source_env_name: str | None = None
    scene_env_args: dict | None = None  # robomimic env_args of the source scene (rig, tool colour)
    action_kinds: list[str] | None = None
    depth_encoder: dict | None = None
    rgb_encoder: dict | None = None
    episodes: int | None = None
    frames: int | None = None
    labelling: dict | None = None
    mix: dict | None = None
    contract_version: int | None = None  # the layout it was written in (:data:`CONTRACT_VERSION`)
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, record: dict) -> Sidecar:
        known = {f.name for f in fields(cls)} - {"extra"}
        return cls(**{k: v for k, v in record.items() if k in known},
                   extra={k: v for k, v in record.items() if k not in known})

    def to_dict(self) -> dict:
        """The JSON record: fields that are set (``labelled`` always), then ``extra``."""
        out = {f.name: getattr(self, f.name) for f in fields(self)
               if f.name != "extra" and (getattr(self, f.name) is not None or f.name == "labelled")}
        return {**out, **self.extra}

    @property
    def recorded_tool_rgba(self) -> tuple[float, ...] | None:
        """The tool colour the source scene was painted with, if the scene records one."""
        rgba = ((self.scene_env_args or {}).get("env_kwargs") or {}).get("tool_rgba")
        return None if rgba is None else tuple(rgba)

    @property
    def rig(self) -> dict | None:
        """The reconstruction rig the source scene was recorded with, if recorded."""
        return self.extra.get("rig") or ((self.scene_env_args or {}).get("env_kwargs") or {}).get("rig")


def read_sidecar(root: Path | str) -> Sidecar:
    """The dataset's :data:`SIDECAR` (an empty record for a dataset this package did not write),
    in today's layout whatever version wrote it (:func:`upgrade_sidecar`)."""
    path = Path(root) / SIDECAR
    if not path.exists():
        return Sidecar()
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(record, dict):
        raise ValueError(f"{path}: not a JSON object")
    return Sidecar.from_dict(upgrade_sidecar(record, str(path)))


def write_sidecar(root: Path | str, sidecar: Sidecar) -> None:
    record = {**sidecar.to_dict(), "contract_version": CONTRACT_VERSION}
    (Path(root) / SIDECAR).write_text(json.dumps(record, indent=1, default=str))


# -- the one upgrade path: a record of an earlier layout read as today's ------------------------
# 1: every sidecar written before the version field (its labeller record in any of the forms
#    that datasets labelled since 2026-12 carry); 2: today's, stamped by write_sidecar.
CONTRACT_VERSION = 2


def upgrade_sidecar(record: dict, where: str = SIDECAR) -> dict:
    """``record`` (a sidecar's JSON) in today's layout: each version's step in turn. A record of a
    newer version than this package reads is refused (its meaning may have changed)."""
    version = record.get("contract_version", 1)
    if not isinstance(version, int) or version < 1:
        raise ValueError(f"{where}: contract_version must be a positive integer, got {version!r}")
    if version > CONTRACT_VERSION:
        raise ValueError(f"{where}: written by a newer lerobot-precise-labels (contract version {version}; this "
                         f"one reads 1 to {CONTRACT_VERSION}): upgrade the package")
    out = dict(record)
    if version < 2 and isinstance(out.get("labelling"), dict) and isinstance(out["labelling"].get("labeller"), dict):
        out["labelling"] = {**out["labelling"], "labeller": upgrade_labeller_record(out["labelling"]["labeller"])}
    out["contract_version"] = CONTRACT_VERSION
    return out


def upgrade_labeller_record(record: dict) -> dict:
    """A labelling run's labeller record (``LabellerConfig.to_record``) of any earlier form in
    today's: every setting a record states is kept; one added since takes the value that made the
    record's labels (the feature was not there: off, 1 frame, 0); a setting the record lacks and
    that has no such value takes today's default when the config is built. Idempotent."""
    d = dict(record)
    d["tracker"] = upgrade_tracker_record(d.get("tracker", {}))
    d.setdefault("points", {})  # before the points settings: the then fixed values, today's defaults
    # a record holds the resolved choice; one without it had no self-calibration
    d["self_calibration"] = {"enabled": False, **d.get("self_calibration", {})}
    # labelled before the identity, depth-agreement and surface-agreement checks: none made its labels
    for check in ("identity", "depth_agreement", "surface_agreement"):
        d.setdefault(check, {"enabled": False})
    # the simulated rig model once sat in the labeller's config (now the labelling record's
    # "simulated_sensor"): not a labeller setting
    d.pop("rig", None)
    d.pop("depth_noise", None)
    # before the smoothers, the noise-aware gripper rule and its travel test
    d.setdefault("opening_smoothing_frames", 1)
    d.setdefault("gripper_noise_multiple", 0.0)
    d.setdefault("gripper_event_travel_m", 0.0)
    d.setdefault("pose_smoothing", {"window_frames": 1})
    if isinstance(d.get("action"), dict):
        d["action"] = upgrade_rule_record(d["action"])
    return d


def upgrade_tracker_record(record: dict) -> dict:
    """The tracker's record (``TrackerConfig.to_record``) of any earlier form in today's nested one."""
    d = dict(record)
    if "icp" not in d and "icp_max_iterations" in d:  # flat record: {icp_max_iterations, global_voxel_m, ...}
        d = {"icp": {"max_correspondence_m": d.pop("icp_max_correspondence_m"),
                     "max_iterations": d.pop("icp_max_iterations"), "max_points": d.pop("icp_max_points"),
                     "huber_m": d.pop("huber_m"), "opening_damping": d.pop("opening_damping")},
             "opening": {"min_finger_points": d.pop("min_finger_points"),
                         "truncation_m": d.pop("opening_truncation_m")},
             "global_registration": {"voxel_m": d.pop("global_voxel_m"),
                                     "ransac_iterations": d.pop("ransac_iterations"), "seed": d.pop("seed")},
             **d}
    if isinstance(d.get("global_registration"), dict):
        glob = dict(d["global_registration"])
        for part in ("normal", "feature"):  # before the neighbourhoods were objects: flat fields
            if f"{part}_radius_voxels" in glob:
                glob[f"{part}s"] = {"radius_voxels": glob.pop(f"{part}_radius_voxels"),
                                    "max_nn": glob.pop(f"{part}_max_nn")}
        d["global_registration"] = glob
    return d


def upgrade_rule_record(record: dict) -> dict:
    """An action rule's record of any earlier form in today's."""
    d = dict(record)
    # before the release lead: one lead (2 frames by default then) served both directions
    d.setdefault("gripper_release_lead_frames", d.get("gripper_lead_frames", 2))
    return d


def calibration_entry(K: np.ndarray, height_px: int, width_px: int, *, camera_to_world=None,
                      camera_to_tool=None) -> dict:
    entry = {"K": np.asarray(K).round(9).tolist(), "height": int(height_px), "width": int(width_px),
             "convention": "opencv (x right, y down, z forward); row 0 at the top; depth = metric z"}
    if camera_to_world is not None:
        entry["mount"] = "world"
        entry["camera_to_world"] = np.asarray(camera_to_world).round(9).tolist()
    if camera_to_tool is not None:
        entry["mount"] = "tool"
        entry["camera_to_tool"] = np.asarray(camera_to_tool).round(9).tolist()
    return entry


def read_calibration(features: dict, camera: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(K, camera_to_world or None) of a camera from a dataset's features."""
    cal = features[rgb_key(camera)]["info"]["calibration"]
    T = cal.get("camera_to_world")
    return np.asarray(cal["K"], dtype=np.float64), (None if T is None else np.asarray(T, dtype=np.float64))
