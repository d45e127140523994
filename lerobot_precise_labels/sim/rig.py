"""The calibrated camera rig: fixed external RGB-D cameras plus the two policy views.

The rig is pure configuration (dataclasses that serialise to JSON), so it can travel inside
robomimic's ``env_args`` and rebuild exactly the same cameras in any process. The cameras are
inserted into the MuJoCo model by :mod:`lerobot_precise_labels.sim.envs`.

Design choices (why the defaults are what they are):
- Reconstruction cameras sit on a ring around the table at two heights and look at the
  middle of the workspace, so the tool is seen from the front, both sides and from above
  the robot's shoulders wherever the tasks take it. The arena's own ``birdview`` sees the
  tool nearly edge-on and tiny, so it is not part of the default rig.
- The wrist camera hangs off the *gripper* body, not the arm: robosuite's
  ``robot0_eye_in_hand`` is attached to the arm's ``right_hand`` body, whose frame differs
  between IIWA and Panda, so only a gripper-mounted camera gives the same view on both.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from lerobot_precise_labels.checks import require_at_least


@dataclass
class FixedCameraSpec:
    """A fixed world camera given by where it is and what it looks at (metres, world frame)."""

    name: str
    pos_m: tuple[float, float, float]
    lookat_m: tuple[float, float, float]
    fovy_deg: float = 45.0

    def xyaxes(self) -> list[float]:
        """MuJoCo ``xyaxes`` (camera x = image right, camera y = image up, looks along -z)."""
        forward = np.asarray(self.lookat_m, float) - np.asarray(self.pos_m, float)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        if np.linalg.norm(right) < 1e-6:  # looking straight down: pick image right = -y
            right = np.array([0.0, -1.0, 0.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        return [*right.tolist(), *up.tolist()]


@dataclass
class WristCameraSpec:
    """A camera rigidly attached to the gripper's root body (pose in that body's frame)."""

    name: str = "wrist"
    # Same pose relative to the Panda gripper as robosuite's Panda `eye_in_hand` camera
    # (0.05 m along the hand's x, looking along the approach axis), re-expressed in the
    # gripper body frame (rotated -90 deg about z from the hand): see docs/rig.md.
    pos_m: tuple[float, float, float] = (0.0, 0.05, 0.0)
    quat_wxyz: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 0.0)
    fovy_deg: float = 75.0


def default_reconstruction_cameras() -> list[FixedCameraSpec]:
    """Four cameras around the workspace (table centre at the world origin, top at z=0.8 m)."""
    target = (0.02, 0.0, 0.95)
    return [
        FixedCameraSpec("rig_front_left", (0.72, 0.45, 1.35), target, 50.0),
        FixedCameraSpec("rig_front_right", (0.72, -0.45, 1.35), target, 50.0),
        FixedCameraSpec("rig_back_left", (-0.20, 0.72, 1.45), target, 50.0),
        FixedCameraSpec("rig_back_right", (-0.20, -0.72, 1.45), target, 50.0),
    ]


@dataclass
class RigConfig:
    """Every camera that records a demonstration, and the image sizes it records at."""

    reconstruction_cameras: list[FixedCameraSpec] = field(default_factory=default_reconstruction_cameras)
    reconstruction_height_px: int = 256
    reconstruction_width_px: int = 256
    wrist_camera: WristCameraSpec = field(default_factory=WristCameraSpec)
    # Policy views of the reference setup: the arena's agentview and our wrist camera, RGB.
    policy_cameras: tuple[str, ...] = ("agentview", "wrist")
    policy_height_px: int = 84
    policy_width_px: int = 84

    @property
    def reconstruction_camera_names(self) -> list[str]:
        return [c.name for c in self.reconstruction_cameras]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def validate(self) -> RigConfig:
        """Refuse sizes and camera fields that would fail late, inside the rendering shards; the
        message names the field (callers add the file)."""
        for name in ("reconstruction_height_px", "reconstruction_width_px", "policy_height_px", "policy_width_px"):
            value = getattr(self, name)
            # video encoders take even sizes only (4:2:0 chroma)
            if isinstance(value, bool) or not isinstance(value, int) or value < 16 or value % 2:
                raise ValueError(f"{name} must be an even whole number of pixels >= 16, got {value!r}")
        for cam in self.reconstruction_cameras:
            for field_name in ("pos_m", "lookat_m"):
                v = getattr(cam, field_name)
                if len(v) != 3 or not all(isinstance(x, int | float) and np.isfinite(x) for x in v):
                    raise ValueError(f"camera {cam.name!r}: {field_name} needs 3 finite numbers (metres), got {list(v)}")
            if np.allclose(cam.pos_m, cam.lookat_m):
                raise ValueError(f"camera {cam.name!r}: lookat_m equals pos_m (no viewing direction)")
            if not isinstance(cam.fovy_deg, int | float) or not 0 < cam.fovy_deg < 180:
                raise ValueError(f"camera {cam.name!r}: fovy_deg must be in (0, 180), got {cam.fovy_deg!r}")
        return self

    @classmethod
    def from_dict(cls, d: dict | None) -> RigConfig:
        if d is None:
            return cls()
        d = dict(d)
        cams = d.get("reconstruction_cameras", [dataclasses.asdict(c) for c in default_reconstruction_cameras()])
        if not isinstance(cams, list | tuple):
            raise ValueError(f"reconstruction_cameras must be a list of cameras, got {type(cams).__name__}")
        d["reconstruction_cameras"] = []
        for i, c in enumerate(cams):
            if not isinstance(c, dict):
                raise ValueError(f"reconstruction_cameras[{i}] must be a mapping, got {type(c).__name__}")
            missing = [k for k in ("name", "pos_m", "lookat_m") if k not in c]
            if missing:
                raise ValueError(f"reconstruction_cameras[{i}] ({c.get('name', 'unnamed')!r}) lacks {missing}")
            d["reconstruction_cameras"].append(
                FixedCameraSpec(name=c["name"], pos_m=tuple(c["pos_m"]), lookat_m=tuple(c["lookat_m"]),
                                fovy_deg=c.get("fovy_deg", FixedCameraSpec.fovy_deg)))
        if "wrist_camera" in d:
            w = d["wrist_camera"]
            d["wrist_camera"] = WristCameraSpec(
                name=w["name"], pos_m=tuple(w["pos_m"]), quat_wxyz=tuple(w["quat_wxyz"]), fovy_deg=w["fovy_deg"]
            )
        if "policy_cameras" in d:
            d["policy_cameras"] = tuple(d["policy_cameras"])
        return cls(**d)


RIG_FILE_SUFFIXES = (".json", ".yaml", ".yml")


def load_rig_file(path) -> RigConfig:
    """A :class:`RigConfig` from a JSON or YAML file (``--rig=...`` of generate and convert).

    The file holds :class:`RigConfig`'s fields; any it leaves out keep their defaults, e.g.::

        reconstruction_height_px: 320
        reconstruction_width_px: 320
        reconstruction_cameras:
          - {name: cam_left, pos_m: [0.7, 0.5, 1.4], lookat_m: [0.0, 0.0, 0.95], fovy_deg: 50}

    The policy views are part of the dataset contract (``contract.POLICY_CAMERAS``), so a file
    that names others is refused, as is an unknown field, naming the file.
    """
    import json
    from pathlib import Path

    from lerobot_precise_labels.contract import POLICY_CAMERAS

    path = Path(path)
    if path.suffix.lower() not in RIG_FILE_SUFFIXES:
        raise ValueError(f"--rig={path}: expected a {' / '.join(RIG_FILE_SUFFIXES)} file")
    if not path.is_file():
        raise ValueError(f"--rig={path}: no such file")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as e:  # noqa: BLE001  (json and yaml raise different errors)
        raise ValueError(f"--rig={path}: not valid {path.suffix[1:].upper()}: {e}") from e
    if not isinstance(data, dict):
        raise ValueError(f"--rig={path}: expected a mapping of RigConfig fields, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(RigConfig)}
    if unknown := sorted(set(data) - known):
        raise ValueError(f"--rig={path}: unknown field(s) {unknown}; RigConfig has {sorted(known)}")
    try:
        rig = RigConfig.from_dict(data).validate()
    except KeyError as e:
        raise ValueError(f"--rig={path}: a camera lacks its {e} field") from e
    except (TypeError, ValueError) as e:
        raise ValueError(f"--rig={path}: {e}") from e
    if tuple(rig.policy_cameras) != tuple(POLICY_CAMERAS):
        raise ValueError(f"--rig={path}: policy_cameras {list(rig.policy_cameras)} differ from the dataset "
                         f"contract's {list(POLICY_CAMERAS)}; policies and the rollout env read those")
    if not rig.reconstruction_cameras:
        raise ValueError(f"--rig={path}: no reconstruction_cameras")
    names = [c.name for c in rig.reconstruction_cameras]
    if len(set(names)) != len(names):
        raise ValueError(f"--rig={path}: camera names repeat: {names}")
    return rig


def rig_with_size(rig: RigConfig, size_px: int | None, rig_file=None) -> RigConfig:
    """``rig`` with square reconstruction views of ``size_px`` (None: as it is). A size that
    contradicts a rig file's own is refused: the explicit values disagree."""
    if size_px is None:
        return rig
    require_at_least("--reconstruction_size_px", size_px, 16)
    own = (rig.reconstruction_height_px, rig.reconstruction_width_px)
    if rig_file is not None and own != (size_px, size_px):
        raise ValueError(f"--reconstruction_size_px={size_px} contradicts --rig={rig_file} "
                         f"({own[0]} x {own[1]} px); set the size in one of them")
    rig = dataclasses.replace(rig)
    rig.reconstruction_height_px = rig.reconstruction_width_px = size_px
    try:
        return rig.validate()
    except ValueError as e:
        raise ValueError(f"--reconstruction_size_px={size_px}: {e}") from None

