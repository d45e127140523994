"""Action-label rules: from a realised tool trajectory to the setpoints a robot's controller needs.

A TD action is what the robot was *told*, not where it went: robosuite's OSC_POSE is a PD law
on a unit-mass task space, ``x'' = kp (g - x) - kd x'`` with ``kd = 2 zeta sqrt(kp)``, the
goal ``g`` held for the substeps of one control period. The setpoint leads the pose it
produces by about 4 frames at 20 Hz (docs/actions.md), so the paper's "pose at t+1" under-
commands every motion. The rules here turn a realised trajectory (estimated by the labeller,
or the simulator's truth with ``--oracle=true``) into action labels:

- ``next_pose`` (``frames=k``): the pose at t+k; k=1 is the paper's rule, kept as baseline.
- ``controller_inverse``: the PD law solved for the goal, ``g = x + (x'' + kd x') / kp``, with
  the derivatives taken mid-interval (the goal is held over [t, t+1]), for position and for
  rotation in the world-frame tangent space; gains and rate come from the rollout robot's
  controller config. The trajectory is first smoothed by a local polynomial (Savitzky-Golay),
  which keeps a step much sharper than a moving average of the same noise reduction.
- ``fitted``: a linear model of ``setpoint - pose`` from a window of realised poses, fitted on
  a TD dataset's own (realised pose, commanded setpoint) pairs (``fit-action-model``): for a
  robot whose controller is a black box, a few TD demonstrations calibrate it.
- ``ilc``: ``controller_inverse`` refined by iterative learning control on the test robot's
  simulated arm (sim/free_space.py): the setpoints are played on the arm with nothing on the
  table, and each pass moves every setpoint by ``gain`` times the tracking error
  ``lead_frames`` later. It corrects what the ideal PD law leaves out (the arm's own dynamics
  in fast moves); it needs a model of the robot, and it learns nothing about contact.

All three are linear filters over a window of local coordinates (position offsets and
rotation vectors relative to frame t), so one engine, :func:`apply_window_filter`, runs them;
a rule is its filter weights. The gripper channel is read off the finger opening, leading it
by the gripper's own lag, one per direction (``gripper_lead_frames`` for closing,
``gripper_release_lead_frames`` for opening; ``fitted`` measures both on the TD data).
"""

from __future__ import annotations

import json
from dataclasses import asdict, astuple, dataclass, field
from pathlib import Path
from typing import ClassVar

import draccus
import numpy as np

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.geometry import matrix_from_rot6d, rot6d_from_matrix, world_rotvec_between

MODEL_FORMAT = "lerobot-precise-labels/linear-window-action-model/v1"
# The rule a flag-less `label` uses, chosen by benchmarks/executability.py (docs/actions.md).
DEFAULT_RULE = "controller_inverse"


@dataclass(frozen=True)
class GripperLeads:
    """How many frames the gripper command leads the finger motion it causes, per direction."""

    # The command reads the finger motion over the next this-many frames, one lead per direction,
    # because the gripper lags differently each way. robosuite's Panda fingers move more than 1 mm
    # the frame after a close command (64 of 64 commands), but a released grip creeps first: 3-6
    # frames to 1 mm (40 releases of 31-49 mm wide objects). 48 episodes (six tasks, Panda and
    # iiwa, seed 100; not the benchmarks' episodes), true openings: the rule with these leads
    # matches the commands on 99.88% of 13,603 frames; the former rule (one lead of 2 frames,
    # read frame by frame) on 98.40%.
    close_frames: int = 1
    release_frames: int = 5


# -- rule configs (a draccus choice: --labeller.action.type=...) --------------------------------
@dataclass
class ActionRuleConfig(draccus.ChoiceRegistry):
    """How ``action[t]`` is built from the realised trajectory (see the module docstring)."""

    # the gripper command's lead over the finger motion, closing and opening (GripperLeads says
    # why these defaults)
    gripper_lead_frames: int = GripperLeads.close_frames
    gripper_release_lead_frames: int = GripperLeads.release_frames

    @classmethod
    def default_choice_name(cls) -> str:
        # `--labeller.action.smoothing_window_frames=12` without `.type=` refines the default rule
        return DEFAULT_RULE

    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    def validate(self) -> None:
        for name in ("gripper_lead_frames", "gripper_release_lead_frames"):
            require_at_least(f"--labeller.action.{name}", getattr(self, name), 0)

    def to_record(self) -> dict:
        """What the dataset's meta and card record: the rule's name and every parameter."""
        return {"type": self.type, **asdict(self)}

    # whether refine() simulates the arm (ilc): then the actions are not the window filter's
    # alone, and an analysis of the filter (the executability benchmark's noise sensitivity)
    # does not describe the rule
    simulates_arm: ClassVar[bool] = False

    def refine(self, action: np.ndarray, pos_m: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, list[IlcPass]]:
        """The (T, 10) actions after the rule's refinement of its filter's setpoints (and the
        gripper commands) for the trajectory ``pos_m`` / ``rot``, and the tracking error of each
        refinement pass (the labeller records it per episode); the window filters have none."""
        return action, []


@ActionRuleConfig.register_subclass("next_pose")
@dataclass
class NextPoseConfig(ActionRuleConfig):
    """action[t] = pose at t + frames (the paper's rule with frames=1)."""

    frames: int = 1

    def validate(self) -> None:
        super().validate()
        require_at_least("--labeller.action.frames", self.frames, 1)


@ActionRuleConfig.register_subclass("controller_inverse")
@dataclass
class ControllerInverseConfig(ActionRuleConfig):
    """The setpoint that the test robot's PD controller needs to follow the trajectory."""

    # whose controller: the rollout arm's robosuite OSC_POSE config supplies kp, damping ratio
    # and the control rate (sim/robots.py's table of them), unless the gains are given here
    robot: str = "panda"
    kp: float | None = None
    damping_ratio: float | None = None
    control_freq_hz: float | None = None
    # The derivatives come from a local least-squares polynomial (Savitzky-Golay) through this
    # many frames, centred on t+1/2 (even, >= 4; 4 with polyorder 3 interpolates: no smoothing).
    # Measured on Panda TD (docs/actions.md): on true poses 8 frames cost about 0.1 mm of median
    # setpoint error; with 1 mm of pose noise they cut the setpoint noise several-fold.
    smoothing_window_frames: int = 8
    smoothing_polyorder: int = 3

    def validate(self) -> None:
        super().validate()
        w, p = self.smoothing_window_frames, self.smoothing_polyorder
        if w < 4 or w % 2:
            raise ValueError(f"--labeller.action.smoothing_window_frames must be even and >= 4, got {w}")
        if not 2 <= p < w:
            raise ValueError(f"--labeller.action.smoothing_polyorder must be in [2, {w - 1}], got {p}")
        for name in ("kp", "damping_ratio", "control_freq_hz"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"--labeller.action.{name} must be > 0, got {value}")

    def resolved(self) -> ControllerInverseConfig:
        """A copy with the gains read from the robot's controller config where not given."""
        if None not in (self.kp, self.damping_ratio, self.control_freq_hz):
            return self
        from lerobot_precise_labels.sim.robots import controller_gains_data  # data: no simulator

        kp, zeta, freq = controller_gains_data(self.robot)
        return ControllerInverseConfig(
            gripper_lead_frames=self.gripper_lead_frames, gripper_release_lead_frames=self.gripper_release_lead_frames,
            robot=self.robot,
            kp=self.kp if self.kp is not None else kp,
            damping_ratio=self.damping_ratio if self.damping_ratio is not None else zeta,
            control_freq_hz=self.control_freq_hz if self.control_freq_hz is not None else freq,
            smoothing_window_frames=self.smoothing_window_frames, smoothing_polyorder=self.smoothing_polyorder)


@ActionRuleConfig.register_subclass("ilc")
@dataclass
class IlcConfig(ControllerInverseConfig):
    """``controller_inverse``, then ``iterations`` passes of iterative learning control on the
    simulated arm of ``robot`` in free space (the module docstring)."""

    # Measured on Lift TD episodes (tests/test_actions.py, seed 3): free-space tracking p95
    # 4.46 / 2.24 / 1.24 / 1.29 / 1.23 mm after 0-4 passes in the first episode; each pass takes
    # about 1.4 s for those 120 frames (shared cores).
    iterations: int = 4
    # a setpoint's effect on the pose peaks a few frames later (the PD lag): each setpoint is
    # moved by the error this many frames after it
    lead_frames: int = 2
    # below 1 so a pass does not overshoot its correction (0.7 converged in every episode tried;
    # the first value tried, not tuned)
    gain: float = 0.7
    # The most a setpoint may move from controller_inverse's, so a frame the arm cannot reach
    # (an HD demonstration's start, 10-20 mm from the Panda's; a push the iiwa made into the
    # coffee machine) does not wind the correction up: unclipped, coffee D1's HD labels moved
    # by up to 128 mm and their p95 error to the iiwa's commands rose from 28 to 73 mm. The
    # fast transfers that need the rule call for about 20 mm (three-piece assembly).
    max_correction_m: float = 0.03
    max_correction_deg: float = 10.0
    # While the gripper is commanded closed the fingers may hold an object in contact, which the
    # free-space arm cannot know: on square, where the nut meets the peg, the iiwa's realised
    # path is pushed back 19 mm; refined there, the labels command that push-back (-20 mm) on top
    # of the peg's own. So those frames keep controller_inverse's setpoints unless this is true.
    refine_while_closed: bool = False

    def validate(self) -> None:
        super().validate()
        require_at_least("--labeller.action.iterations", self.iterations, 1)
        require_at_least("--labeller.action.lead_frames", self.lead_frames, 0)
        if not 0.0 < self.gain <= 1.0:
            raise ValueError(f"--labeller.action.gain must be in (0, 1], got {self.gain}")
        for name in ("max_correction_m", "max_correction_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--labeller.action.{name} must be > 0, got {getattr(self, name)}")

    simulates_arm: ClassVar[bool] = True

    def refine(self, action: np.ndarray, pos_m: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, list[IlcPass]]:
        return refine_by_ilc(action, pos_m, rot, self)


@ActionRuleConfig.register_subclass("fitted")
@dataclass
class FittedConfig(ActionRuleConfig):
    """A linear window model fitted on TD data (``lerobot-precise-labels fit-action-model``)."""

    model: Path | None = None
    # the model file's own gripper leads replace gripper_lead_frames and gripper_release_lead_frames
    # unless this is false
    use_model_gripper_lead: bool = True

    def validate(self) -> None:
        super().validate()
        if self.model is None:
            raise ValueError("--labeller.action.type=fitted needs --labeller.action.model=FILE "
                             "(made by `lerobot-precise-labels fit-action-model`)")
        self.model = Path(self.model)
        if not self.model.exists():
            raise FileNotFoundError(f"--labeller.action.model={self.model}: no such file")

    def to_record(self) -> dict:
        record = super().to_record()
        record["model"] = str(self.model)
        record["model_content"] = WindowModel.load(self.model).to_dict()  # the dataset keeps the model itself
        return record


def rule_from_record(record: dict) -> ActionRuleConfig:
    """Inverse of :meth:`ActionRuleConfig.to_record` (for resumes and workers)."""
    record = dict(record)
    cls = ActionRuleConfig.get_choice_class(record.pop("type"))
    record.pop("model_content", None)
    # records from before the release lead: one lead served both directions
    record.setdefault("gripper_release_lead_frames", record.get("gripper_lead_frames", 2))
    fields = cls.__dataclass_fields__
    return cls(**{k: v for k, v in record.items() if k in fields})


# -- one engine: linear filters over a window of local coordinates -----------------------------
@dataclass
class WindowFilter:
    """``setpoint[t] - pose[t] = sum_j w[j] * (pose[t + offsets[j]] - pose[t])`` (+ bias), per
    position axis; the same with rotation vectors ``log(R[t+j] R[t]^T)`` for rotation."""

    offsets: np.ndarray  # (J,) int frame offsets
    position_weights: np.ndarray  # (J,)
    rotation_weights: np.ndarray  # (J,)
    position_bias_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        self.offsets = np.asarray(self.offsets, dtype=int)
        self.position_weights = np.asarray(self.position_weights, dtype=np.float64)
        self.rotation_weights = np.asarray(self.rotation_weights, dtype=np.float64)
        self.position_bias_m = np.asarray(self.position_bias_m, dtype=np.float64)


def window_coordinates(pos_m: np.ndarray, rot: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, J, 3) position offsets and (T, J, 3) world-frame rotation vectors of frame t+j
    relative to frame t; frames past either end repeat the end frame (the tool rests there)."""
    from scipy.spatial.transform import Rotation  # scipy.spatial: 2 s of import, only when labels are built

    T = len(pos_m)
    idx = np.clip(np.arange(T)[:, None] + np.asarray(offsets)[None, :], 0, T - 1)
    dpos = pos_m[idx] - pos_m[:, None, :]
    rel = np.einsum("tjab,tcb->tjac", rot[idx], rot)  # R[t+j] R[t]^T
    drot = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(T, len(offsets), 3)
    return dpos, drot


def apply_window_filter(pos_m: np.ndarray, rot: np.ndarray, filt: WindowFilter) -> tuple[np.ndarray, np.ndarray]:
    """Setpoint positions (T, 3) and rotations (T, 3, 3) of a trajectory under a window filter."""
    from scipy.spatial.transform import Rotation  # scipy.spatial: 2 s of import, only when labels are built

    dpos, drot = window_coordinates(pos_m, rot, filt.offsets)
    goal_pos = pos_m + np.einsum("tjc,j->tc", dpos, filt.position_weights) + filt.position_bias_m
    goal_rotvec = np.einsum("tjc,j->tc", drot, filt.rotation_weights)
    goal_rot = Rotation.from_rotvec(goal_rotvec).as_matrix() @ rot
    return goal_pos, goal_rot


def next_pose_filter(frames: int) -> WindowFilter:
    return WindowFilter(offsets=[frames], position_weights=[1.0], rotation_weights=[1.0])


def controller_inverse_filter(cfg: ControllerInverseConfig) -> WindowFilter:
    """``g = x + (x'' + kd x') / kp`` at mid-interval t+1/2, as weights over neighbouring frames.

    The goal is held over [t, t+1], so the law is evaluated where its effect is centred: the
    pose, velocity and acceleration at t + 1/2 of the local polynomial through the (smoothed)
    trajectory. With window 4 and polyorder 3 the polynomial interpolates frames t-1 .. t+2,
    close to the mid-interval finite differences ``x' = (x[t+1] - x[t]) / dt`` and
    ``x'' = (x[t+2] - x[t+1] - x[t] + x[t-1]) / (2 dt^2)``.
    """
    c = cfg.resolved()
    c.validate()
    dt = 1.0 / c.control_freq_hz
    kd = 2.0 * c.damping_ratio * np.sqrt(c.kp)
    h = c.smoothing_window_frames // 2
    offsets = np.arange(-h + 1, h + 1)  # frames t-h+1 .. t+h, centred on t + 1/2
    s = offsets - 0.5
    coeffs = np.linalg.pinv(np.vander(s, c.smoothing_polyorder + 1, increasing=True))
    x, v, a = coeffs[0], coeffs[1] / dt, 2.0 * coeffs[2] / dt**2  # value, slope, curvature at s = 0
    w = x + (a + kd * v) / c.kp
    # weights on offsets relative to t; offset 0 contributes nothing (its local coordinate is 0)
    return WindowFilter(offsets=offsets, position_weights=w, rotation_weights=w)


# -- the fitted rule --------------------------------------------------------------------------
@dataclass
class WindowModel:
    """A fitted linear window model (``fit-action-model``), saved as JSON."""

    offsets: list[int]
    position_weights: list[float]
    rotation_weights: list[float]
    position_bias_m: list[float]
    gripper_lead_frames: int  # closing
    fitted_on: dict = field(default_factory=dict)  # provenance: dataset, episodes, frames
    held_out: dict = field(default_factory=dict)  # error on TD episodes the fit did not see
    # opening; None in model files from before the release lead: the closing lead served both
    gripper_release_lead_frames: int | None = None

    def gripper_leads(self) -> GripperLeads:
        release = self.gripper_lead_frames if self.gripper_release_lead_frames is None else self.gripper_release_lead_frames
        return GripperLeads(int(self.gripper_lead_frames), int(release))

    def filter(self) -> WindowFilter:
        return WindowFilter(self.offsets, self.position_weights, self.rotation_weights, self.position_bias_m)

    def to_dict(self) -> dict:
        return {"format": MODEL_FORMAT, **asdict(self)}

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: Path) -> WindowModel:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: not a readable action model ({e})") from e
        if d.pop("format", None) != MODEL_FORMAT:
            raise ValueError(f"{path}: not an action model of format {MODEL_FORMAT!r}")
        return cls(**d)


def fit_window_model(episodes: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                     offsets: np.ndarray, position_noise_m: float = 0.0, rotation_noise_rad: float = 0.0
                     ) -> WindowFilter:
    """Least-squares weights from TD episodes ``(pos (T,3), rot (T,3,3), goal_pos, goal_rot)``.

    One weight per offset, shared by the three axes (the controller is isotropic in its unit-
    mass task space), plus a per-axis position bias (gravity sag, a constant tool-frame offset).
    The fit minimises the expected setpoint error when the poses it is applied to carry white
    noise of ``position_noise_m`` / ``rotation_noise_rad`` per axis: with noise n on every pose
    the prediction error gains ``n[t] (1 - sum w) + sum_j w_j n[t+j]``, whose variance adds
    ``N sigma^2 ((1 - 1'w)^2 + w'w)`` to the squared error (an exact ridge, no tuning). Fitted on
    true TD poses without it, the weights oscillate and amplify 1 mm of noise to about 5 mm.
    """
    offsets = np.asarray(offsets, dtype=int)
    if np.any(offsets == 0):
        raise ValueError("offsets must not include 0 (the pose itself is the origin of the window)")
    J = len(offsets)
    rows_p, rows_r, y_p, y_r = [], [], [], []
    for pos, rot, gpos, grot in episodes:
        dpos, drot = window_coordinates(pos, rot, offsets)
        rows_p.append(dpos.transpose(0, 2, 1).reshape(-1, J))  # (T*3, J): one row per frame and axis
        y_p.append((gpos - pos).reshape(-1))
        rows_r.append(drot.transpose(0, 2, 1).reshape(-1, J))
        y_r.append(world_rotvec_between(grot, rot).reshape(-1))
    Xp, yp, Xr, yr = map(np.concatenate, (rows_p, y_p, rows_r, y_r))

    def noise_terms(sigma: float, n_rows: int, size: int) -> tuple[np.ndarray, np.ndarray]:
        G, h = np.zeros((size, size)), np.zeros(size)
        G[:J, :J] = n_rows * sigma**2 * (np.eye(J) + np.ones((J, J)))
        h[:J] = n_rows * sigma**2
        return G, h

    bias = np.tile(np.eye(3), (len(Xp) // 3, 1))  # per-axis bias columns
    A = np.concatenate([Xp, bias], axis=1)
    G, h = noise_terms(position_noise_m, len(A), J + 3)
    wp = np.linalg.solve(A.T @ A + G + 1e-12 * np.eye(J + 3), A.T @ yp + h)
    G, h = noise_terms(rotation_noise_rad, len(Xr), J)
    wr = np.linalg.solve(Xr.T @ Xr + G + 1e-12 * np.eye(J), Xr.T @ yr + h)
    return WindowFilter(offsets, wp[:J], wr, wp[J:])


# -- applying a rule --------------------------------------------------------------------------
def rule_filter(rule: ActionRuleConfig) -> WindowFilter:
    if isinstance(rule, NextPoseConfig):
        return next_pose_filter(rule.frames)
    if isinstance(rule, ControllerInverseConfig):
        return controller_inverse_filter(rule)
    if isinstance(rule, FittedConfig):
        return WindowModel.load(rule.model).filter()
    raise TypeError(f"no filter for action rule {type(rule).__name__}")


def rule_gripper_leads(rule: ActionRuleConfig) -> GripperLeads:
    """The gripper leads a rule uses (``fitted``: its model's, unless told otherwise)."""
    if isinstance(rule, FittedConfig) and rule.use_model_gripper_lead:
        return WindowModel.load(rule.model).gripper_leads()
    return GripperLeads(int(rule.gripper_lead_frames), int(rule.gripper_release_lead_frames))


def setpoints(pos_m: np.ndarray, rot: np.ndarray, rule: ActionRuleConfig) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) positions and (T, 3, 3) rotations of the action labels of a trajectory (for
    ``ilc``, its starting point: :func:`refine_by_ilc` needs the gripper channel too)."""
    rule.validate()
    return apply_window_filter(np.asarray(pos_m, np.float64), np.asarray(rot, np.float64), rule_filter(rule))


@dataclass
class IlcPass:
    """One pass of :func:`refine_by_ilc`: the simulated arm's tracking error, before the update."""

    position_mm_median: float
    position_mm_p95: float
    rotation_deg_median: float

    def as_row(self) -> tuple[float, float, float]:
        """The pass as one row of ``EpisodeLabels.refinement`` (arrays cross the worker pool)."""
        return astuple(self)

    @classmethod
    def from_row(cls, row) -> IlcPass:
        """The inverse of :meth:`as_row`, rounded as the label summary records it."""
        return cls(*(round(float(v), 3) for v in row))


def refine_by_ilc(action: np.ndarray, pos_m: np.ndarray, rot: np.ndarray, rule: IlcConfig
                  ) -> tuple[np.ndarray, list[IlcPass]]:
    """Actions (T, 10) whose setpoints make ``rule.robot``'s simulated arm follow the trajectory
    ``pos_m`` / ``rot`` (T frames; action t should bring the tool to frame t+1), and the
    tracking error of each pass (the last entry: after the final update)."""
    from scipy.spatial.transform import Rotation  # scipy.spatial: 2 s of import, only when labels are built

    from lerobot_precise_labels.sim.free_space import track_in_free_space  # the simulator, only for this rule

    rule.validate()
    action = np.asarray(action, dtype=np.float64).copy()
    T = len(action)
    target = np.minimum(np.arange(T) + 1, T - 1)  # the frame action t leads to
    later = np.minimum(np.arange(T) + rule.lead_frames, T - 1)
    start_pos, start_6d, start_rot = action[:, :3].copy(), action[:, 3:9].copy(), matrix_from_rot6d(action[:, 3:9])
    goal_rot = start_rot.copy()
    free = np.ones(T) if rule.refine_while_closed else (action[:, 9] <= 0).astype(np.float64)  # command: +1 close
    passes = []
    for k in range(rule.iterations + 1):
        reached = track_in_free_space(action, rule.robot)
        pos_err = pos_m[target] - reached[:, :3]
        rot_err = world_rotvec_between(rot[target], matrix_from_rot6d(reached[:, 3:9]))
        dist_mm = np.linalg.norm(pos_err, axis=1) * 1000
        passes.append(IlcPass(round(float(np.median(dist_mm)), 3), round(float(np.percentile(dist_mm, 95)), 3),
                              round(float(np.degrees(np.median(np.linalg.norm(rot_err, axis=1)))), 3)))
        if k == rule.iterations:
            break
        step = rule.gain * free[:, None]
        action[:, :3] = start_pos + _clip_norm(action[:, :3] + step * pos_err[later] - start_pos, rule.max_correction_m)
        goal_rot = Rotation.from_rotvec(step * rot_err[later]).as_matrix() @ goal_rot
        turn = world_rotvec_between(goal_rot, start_rot)
        goal_rot = Rotation.from_rotvec(_clip_norm(turn, np.radians(rule.max_correction_deg))).as_matrix() @ start_rot
        # frames left alone keep their 6D columns as given (a round trip would move them ~1e-8)
        action[:, 3:9] = np.where(free[:, None] > 0, rot6d_from_matrix(goal_rot), start_6d)
    return action, passes


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Rows of ``v`` (T, 3) scaled down to at most ``limit`` long."""
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(n, 1e-12))


def default_rule() -> ActionRuleConfig:
    return ActionRuleConfig.get_choice_class(DEFAULT_RULE)()
