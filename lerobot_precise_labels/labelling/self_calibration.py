"""Self-calibration from the tool: per-camera extrinsic and depth-scale corrections.

The painted gripper is a known CAD model that every camera sees in hundreds of frames. When a
camera's stored extrinsics are off (a good checkerboard calibration: ~1.5 mm / 0.15 deg), its
tool points sit beside the other cameras' and the multi-view fit is a compromise; when its
depth scale is off by a few tenths of a percent, its points are stretched along its rays.
Both are fixed per recording, so they can be estimated from the recording itself:

1. track the tool on a sample of frames with the current calibration (the multi-view fit);
2. per camera, solve for the rigid world-frame correction (and depth scale) that best
   registers *that camera's* tool points onto the model at the fitted poses, over all sampled
   frames at once (point-to-plane Gauss-Newton with Huber weights);
3. remove the mean correction over cameras (a motion or depth scale shared by every camera
   is the choice of world frame and unit, which the tool cannot pin down), apply, repeat.

Result: :class:`SelfCalibrationResult` (per camera: the correction, how far it moved the
camera, the depth scale, and the residual before and after), stored in the labelled
dataset's sidecar; :func:`apply_corrections` gives the views as the corrected rig sees them.

The world anchor (``anchor_root``): step 3 leaves the world where the cameras' average
calibration puts it, and the labels keep that average error as a constant offset (1.4-1.6 mm
for 4 cameras at 1.5 mm / 0.15 deg, docs/results/2026-12-15-labeling_real_rig.md). A short recording on the same rig with
the robot holding the painted tool has what the tool alone lacks: the tool's pose from the
robot's kinematics. :func:`world_anchor` tracks the tool in it with the refined cameras and
finds the one rigid motion that takes the tracked poses onto the robot's
(:func:`anchor_correction`); applied to every camera, it puts the rig in the robot's frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.geometry import rotation_angle_deg
from lerobot_precise_labels.labelling.gripper_model import GripperModel
from lerobot_precise_labels.labelling.observe import (
    CameraFrame,
    ToolPointsConfig,
    fuse_tool_points,
    tool_points_from_camera,
)
from lerobot_precise_labels.labelling.tracker import GripperTracker, TrackerConfig, invert, small_motion


@dataclass
class SelfCalibrationConfig:
    """``--labeller.self_calibration.*``: refine the rig's calibration from the tool."""

    # None (the default): on for a dataset without the simulator's ground truth (a real
    # recording: its cameras' depth scales are not known to the tenth of a percent that the
    # labels need, docs/results/2026-12-24-depth_agreement.md), off for a simulated one. An
    # explicit true or false is always kept.
    enabled: bool | None = None
    max_frames: int = 240  # frames sampled over the dataset's episodes (evenly, in runs)
    iterations: int = 4  # track -> solve -> apply rounds
    gauss_newton_steps: int = 6  # per camera and round
    inlier_distance_m: float = 0.006  # points farther from the model are not used
    huber_m: float = 0.001  # Huber scale of the residuals (the sensor noise is ~2 mm at 1 m)
    estimate_depth_scale: bool = True
    min_points_per_camera: int = 200  # a camera that saw less of the tool keeps its calibration
    # A LeRobot dataset recorded on the same rig with the robot holding the painted tool (role
    # td, observation.state = the tool pose from the robot's kinematics): fixes the world frame
    # that the tool cannot see (module docstring). None: the cameras' average calibration.
    anchor_root: str | None = None
    anchor_max_frames: int = 120  # frames of the anchor dataset tracked (runs of consecutive frames)
    # tool-frame points compared between tracked and robot poses: the tool origin and one point
    # this far along each axis (the rotation weighs in at this lever arm)
    anchor_lever_m: float = 0.05
    # a frame whose points lie farther than this from the fitted motion is left out and the
    # motion refitted (a wrong fit, or a frame where the robot's state and the image disagree)
    anchor_outlier_mm: float = 3.0
    # the anchor's observation.state holds the robot's joint positions (as lerobot-record stores a
    # robot: the arm's joints first, in rad) instead of the tool pose: the tool pose is then the
    # forward kinematics of this robot's model (sim/robot_check.py; base where the anchor's task
    # scene puts it, or at the world origin for a recording that names no task: the world frame
    # is then the robot's base frame)
    anchor_robot: str | None = None

    def __post_init__(self):
        require_at_least("self_calibration.max_frames", self.max_frames, 10)
        require_at_least("self_calibration.iterations", self.iterations, 1)
        if self.anchor_root is not None:
            self.anchor_root = str(self.anchor_root)
            if self.enabled is False:
                raise ValueError("self_calibration.anchor_root is set but self_calibration.enabled is false: "
                                 "the anchor is a step of self-calibration (pass --labeller.self_calibration."
                                 "enabled=true, or drop the anchor)")
        if self.anchor_robot is not None:
            from lerobot_precise_labels.contract import controller_gains

            if self.anchor_root is None:
                raise ValueError("self_calibration.anchor_robot needs self_calibration.anchor_root (the recording)")
            try:
                controller_gains(self.anchor_robot)  # a robot the project knows
            except KeyError as e:
                raise ValueError(f"self_calibration.anchor_robot: {e.args[0]}") from None
        if self.anchor_root is not None and self.enabled is None:
            self.enabled = True  # the anchor is a step of self-calibration
        if self.anchor_max_frames < 10 or self.anchor_lever_m <= 0 or self.anchor_outlier_mm <= 0:
            raise ValueError(f"self_calibration.anchor_max_frames must be >= 10 and anchor_lever_m, "
                             f"anchor_outlier_mm > 0, got {self.anchor_max_frames}, {self.anchor_lever_m}, "
                             f"{self.anchor_outlier_mm}")


@dataclass
class CameraCorrection:
    """``camera_to_world_corrected = world_correction @ camera_to_world_stored`` and
    ``depth_corrected = depth_stored * depth_factor``."""

    world_correction: np.ndarray = field(default_factory=lambda: np.eye(4))
    depth_factor: float = 1.0
    points_used: int = 0
    rms_before_mm: float = float("nan")
    rms_after_mm: float = float("nan")

    def moved(self, camera_to_world: np.ndarray) -> tuple[float, float]:
        """How far the correction moves the camera: (centre in mm, rotation in deg)."""
        C = self.world_correction
        centre = camera_to_world[:3, 3]
        shift = np.linalg.norm(C[:3, :3] @ centre + C[:3, 3] - centre) * 1000
        return float(shift), float(rotation_angle_deg(C[:3, :3], np.eye(3)))

    def to_record(self, camera_to_world: np.ndarray) -> dict:
        shift_mm, angle_deg = self.moved(camera_to_world)
        return {"world_correction": self.world_correction.round(9).tolist(), "depth_factor": round(self.depth_factor, 7),
                "moved_mm": round(shift_mm, 3), "rotated_deg": round(angle_deg, 4), "points_used": self.points_used,
                "rms_before_mm": round(self.rms_before_mm, 3), "rms_after_mm": round(self.rms_after_mm, 3)}


@dataclass
class WorldAnchorResult:
    """The rigid motion ``correction`` (world <- rig) that takes the tracked tool poses of an
    anchor recording onto the robot's, and how well it does."""

    correction: np.ndarray
    frames_used: int
    frames_rejected: int
    # distance of the probe points (tool origin and lever points) to the robot's, in mm,
    # before and after the correction, over the frames used
    error_before_mm: dict
    error_after_mm: dict

    @property
    def moved_mm_deg(self) -> tuple[float, float]:
        """How far the correction moves the world: translation (mm) and rotation (deg)."""
        C = self.correction
        return float(np.linalg.norm(C[:3, 3]) * 1000), float(rotation_angle_deg(C[:3, :3], np.eye(3)))

    def to_record(self, root: str | None = None) -> dict:
        moved, turned = self.moved_mm_deg
        return {**({"root": str(root)} if root is not None else {}), "correction": self.correction.round(9).tolist(),
                "moved_mm": round(moved, 3), "rotated_deg": round(turned, 4), "frames_used": self.frames_used,
                "frames_rejected": self.frames_rejected, "error_before_mm": self.error_before_mm,
                "error_after_mm": self.error_after_mm}


@dataclass
class SelfCalibrationResult:
    corrections: list[CameraCorrection]
    frames_used: int
    rounds: int
    anchor: dict | None = None  # WorldAnchorResult.to_record, already included in the corrections

    def to_record(self, stored_camera_to_world: list[np.ndarray], names: list[str] | None = None) -> dict:
        names = names or [f"camera_{i}" for i in range(len(self.corrections))]
        return {"frames_used": self.frames_used, "rounds": self.rounds,
                "cameras": {n: c.to_record(T) for n, c, T in zip(names, self.corrections, stored_camera_to_world, strict=False)},
                **({"world_anchor": self.anchor} if self.anchor is not None else {})}

    @classmethod
    def from_record(cls, record: dict) -> SelfCalibrationResult:
        cams = [CameraCorrection(np.asarray(c["world_correction"], dtype=np.float64), float(c["depth_factor"]),
                                 int(c["points_used"]), float(c["rms_before_mm"]), float(c["rms_after_mm"]))
                for c in record["cameras"].values()]
        return cls(cams, int(record["frames_used"]), int(record["rounds"]), record.get("world_anchor"))


def apply_corrections(views: list[CameraFrame], corrections: list[CameraCorrection] | None) -> list[CameraFrame]:
    if not corrections:
        return views
    if len(corrections) != len(views):
        raise ValueError(f"self-calibration has {len(corrections)} cameras, the frame has {len(views)}")
    return [replace(v, depth_m=v.depth_m * np.float32(c.depth_factor),
                    camera_to_world=c.world_correction @ v.camera_to_world) for v, c in zip(views, corrections, strict=False)]


def _rigid_from_step(step: np.ndarray) -> np.ndarray:
    return small_motion(step[:6])


def self_calibrate(frames: list[list[CameraFrame]], model: GripperModel, colour, *, erode_px: int = 0,
                   tracker: TrackerConfig | None = None, points: ToolPointsConfig | None = None,
                   cfg: SelfCalibrationConfig | None = None, show_progress: bool = False) -> SelfCalibrationResult:
    """Per-camera corrections from tracked frames (see the module docstring). ``frames`` should
    be runs of consecutive frames (the tracker follows the tool from frame to frame)."""
    cfg = cfg or SelfCalibrationConfig(enabled=True)
    if not frames:
        raise ValueError("self-calibration needs frames")
    n_cam = len(frames[0])
    corr = [CameraCorrection() for _ in range(n_cam)]
    trk = GripperTracker(model, tracker or TrackerConfig())
    pts_cfg = points or ToolPointsConfig()
    from tqdm import tqdm

    bar = tqdm(total=(cfg.iterations + 1) * sum(f is not None for f in frames), desc="self-calibration",
               unit="frame", disable=not show_progress)

    def track():
        """Track every frame with the current corrections: per-camera samples and the poses."""
        trk.reset()
        per_cam: list[list] = [[] for _ in range(n_cam)]
        poses: dict[int, np.ndarray] = {}
        for k, views in enumerate(frames):
            if views is None:  # a break between runs: re-acquire
                trk.reset()
                continue
            bar.update()
            vc = apply_corrections(views, corr)
            est = trk.update(fuse_tool_points(vc, colour, erode_px=erode_px, points=pts_cfg))
            if est.flagged:
                continue
            poses[k] = est.world_from_tool
            tool_from_world = invert(est.world_from_tool)
            centre = est.world_from_tool[:3, 3]
            for i, v in enumerate(vc):
                p = tool_points_from_camera(v, colour, erode_px, (pts_cfg.depth_min_m, pts_cfg.depth_max_m))
                p = p[np.linalg.norm(p - centre, axis=1) < pts_cfg.tool_radius_m]
                if len(p):
                    per_cam[i].append((p, tool_from_world, v.camera_to_world[:3, 3].copy(), est.opening_m))
        return per_cam, poses

    for round_ in range(cfg.iterations):
        per_cam, poses = track()
        steps = []
        for i in range(n_cam):
            step, before, _, npts = _solve_camera(trk, per_cam[i], cfg)
            steps.append(step)
            if round_ == 0:
                corr[i].rms_before_mm = before
            corr[i].points_used = npts
        moving = [s for s in steps if s is not None]
        if not moving:
            break
        # Gauge: a motion or a depth scale shared by every camera is the choice of world frame
        # and unit, which the tool cannot see (without this the cameras drifted together by
        # -0.27% in depth scale on lift). The cameras' mean step is removed: with independent
        # camera errors, the smallest corrections that make the cameras agree (the most
        # probable ones) leave the world where the cameras' average calibration puts it. The
        # labels keep that average error as a constant offset (for 4 cameras at 1.5 mm /
        # 0.15 deg, ~1 mm); aligning instead to the uncorrected multi-view fit was worse on
        # structured_light lift (1.23 against 0.66 mm median).
        mean_step = np.mean(moving, axis=0)
        for i, s in enumerate(steps):
            if s is None:
                continue
            s = s - mean_step
            corr[i].world_correction = _rigid_from_step(s) @ corr[i].world_correction
            corr[i].depth_factor *= float(1.0 + s[6])
    per_cam, poses = track()  # the residuals after the last round
    for i in range(n_cam):
        corr[i].rms_after_mm = _rms(trk, per_cam[i], cfg)
    bar.close()
    return SelfCalibrationResult(corr, len(poses), cfg.iterations)


def _probe_points(T: np.ndarray, lever_m: float) -> np.ndarray:
    """[N, 4, 3]: per pose, the tool origin and one point ``lever_m`` along each tool axis."""
    probes = np.vstack([np.zeros(3), lever_m * np.eye(3)])
    return np.einsum("nij,kj->nki", T[:, :3, :3], probes) + T[:, None, :3, 3]


def _stats_mm(d_m: np.ndarray) -> dict:
    d = np.asarray(d_m) * 1000
    return {"median": round(float(np.median(d)), 4), "p95": round(float(np.percentile(d, 95)), 4),
            "max": round(float(np.max(d)), 4)}


def anchor_correction(tracked: np.ndarray, robot: np.ndarray, cfg: SelfCalibrationConfig | None = None
                      ) -> WorldAnchorResult:
    """The rigid ``C`` minimising the squared distances between ``C @ tracked[n] @ p`` and
    ``robot[n] @ p`` over every pose pair ``n`` ([N, 4, 4] each) and probe point ``p`` (Kabsch),
    refitted without the frames farther than ``anchor_outlier_mm`` until none is left out."""
    cfg = cfg or SelfCalibrationConfig()
    tracked, robot = np.asarray(tracked, dtype=np.float64), np.asarray(robot, dtype=np.float64)
    if tracked.shape != robot.shape or tracked.ndim != 3 or tracked.shape[1:] != (4, 4):
        raise ValueError(f"anchor: tracked {tracked.shape} and robot {robot.shape} poses must both be [N, 4, 4]")
    if len(tracked) < 3:
        raise ValueError(f"anchor: {len(tracked)} pose pairs; at least 3 are needed")
    a, b = _probe_points(tracked, cfg.anchor_lever_m), _probe_points(robot, cfg.anchor_lever_m)
    keep = np.ones(len(a), dtype=bool)
    for _ in range(10):
        x, y = a[keep].reshape(-1, 3), b[keep].reshape(-1, 3)
        mx, my = x.mean(axis=0), y.mean(axis=0)
        U, _, Vt = np.linalg.svd((x - mx).T @ (y - my))
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
        C = np.eye(4)
        C[:3, :3], C[:3, 3] = R, my - R @ mx
        after = np.linalg.norm(a @ R.T + C[:3, 3] - b, axis=2).max(axis=1)  # per frame, its worst probe
        new_keep = after * 1000 <= cfg.anchor_outlier_mm
        if new_keep.sum() < 3 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    before = np.linalg.norm(a - b, axis=2).max(axis=1)
    return WorldAnchorResult(C, int(keep.sum()), int((~keep).sum()), _stats_mm(before[keep]), _stats_mm(after[keep]))


def world_anchor(frames: list[list[CameraFrame] | None], robot_poses: list[np.ndarray | None], model: GripperModel,
                 colour, corrections: list[CameraCorrection], *, erode_px: int = 0,
                 tracker: TrackerConfig | None = None, points: ToolPointsConfig | None = None,
                 cfg: SelfCalibrationConfig | None = None) -> WorldAnchorResult:
    """Track the tool in an anchor recording's ``frames`` (runs separated by ``None``) through the
    refined cameras and fit :func:`anchor_correction` against the robot's tool poses (one
    [4, 4] per frame, ``None`` at the breaks). Flagged frames are not used."""
    trk = GripperTracker(model, tracker or TrackerConfig())
    pts_cfg = points or ToolPointsConfig()
    tracked, robot = [], []
    for views, T_robot in zip(frames, robot_poses, strict=True):
        if views is None:
            trk.reset()
            continue
        est = trk.update(fuse_tool_points(apply_corrections(views, corrections), colour, erode_px=erode_px,
                                          points=pts_cfg))
        if not est.flagged and est.world_from_tool is not None:
            tracked.append(est.world_from_tool)
            robot.append(T_robot)
    if len(tracked) < 3:
        raise ValueError(f"anchor: the tool was tracked in {len(tracked)} of the anchor's frames; at least 3 "
                         "are needed (is the painted tool in view, in the same colour?)")
    return anchor_correction(np.stack(tracked), np.stack(robot), cfg)


def anchored(corrections: list[CameraCorrection], anchor: WorldAnchorResult) -> list[CameraCorrection]:
    """The corrections with the anchor's world motion applied to every camera."""
    return [replace(c, world_correction=anchor.correction @ c.world_correction) for c in corrections]


def _rms(trk: GripperTracker, samples, cfg: SelfCalibrationConfig) -> float:
    """RMS point-to-plane residual (mm) of one camera's inlier points at the tracked poses."""
    res = []
    for p, A, _, opening in samples:
        x = p @ A[:3, :3].T + A[:3, 3]
        q, n, d, _ = trk._nearest(x, opening)
        ok = d <= cfg.inlier_distance_m
        res.append(np.einsum("ij,ij->i", x[ok] - q[ok], n[ok]))
    r = np.concatenate(res) if res else np.zeros(0)
    return float(np.sqrt(np.mean(r ** 2)) * 1000) if len(r) else float("nan")


def _solve_camera(trk: GripperTracker, samples, cfg: SelfCalibrationConfig):
    """World-frame small motion + depth-scale change (7) of one camera's points onto the model."""
    if not samples:
        return None, float("nan"), float("nan"), 0
    pts = [s[0] for s in samples]
    total = sum(len(p) for p in pts)
    if total < cfg.min_points_per_camera:
        return None, float("nan"), float("nan"), total
    step = np.zeros(7)

    def residuals(step):
        R = small_motion(step[:6])
        rows, res, weights = [], [], []
        for (_p, A, origin, opening), raw in zip(samples, pts, strict=False):
            # the candidate correction: scale along the rays, then the rigid motion
            y = origin + (raw - origin) * (1.0 + step[6])
            y = y @ R[:3, :3].T + R[:3, 3]
            x = y @ A[:3, :3].T + A[:3, 3]
            q, n, d, _ = trk._nearest(x, opening)
            ok = d <= cfg.inlier_distance_m
            if not ok.any():
                continue
            xo, qo, no, yo = x[ok], q[ok], n[ok], y[ok]
            r = np.einsum("ij,ij->i", xo - qo, no)
            n_w = no @ A[:3, :3]  # tool-frame normal in the world
            ray = (yo - (R[:3, :3] @ origin + R[:3, 3])) / (1.0 + step[6])
            rows.append(np.concatenate([np.cross(yo, n_w), n_w, np.einsum("ij,ij->i", n_w, ray)[:, None]], axis=1))
            res.append(r)
            weights.append(1.0 / np.maximum(1.0, np.abs(r) / cfg.huber_m))
        if not res:
            return None
        return np.concatenate(rows), np.concatenate(res), np.concatenate(weights)

    first = residuals(step)
    if first is None:
        return None, float("nan"), float("nan"), total
    before = float(np.sqrt(np.mean(first[1] ** 2)) * 1000)
    J, r, w = first
    for _ in range(cfg.gauss_newton_steps):
        if not cfg.estimate_depth_scale:
            J = J[:, :6]
        Jw = J * w[:, None]
        A = Jw.T @ J + 1e-9 * np.eye(J.shape[1])
        delta = np.linalg.solve(A, -Jw.T @ r)
        if not cfg.estimate_depth_scale:
            delta = np.concatenate([delta, [0.0]])
        # compose small motions (rotation vector + translation are small: first order is exact enough)
        step = step + delta
        nxt = residuals(step)
        if nxt is None:
            break
        J, r, w = nxt
        if np.linalg.norm(delta[:3]) < 1e-7 and np.linalg.norm(delta[3:6]) < 1e-7 and abs(delta[6]) < 1e-7:
            break
    after = float(np.sqrt(np.mean(r ** 2)) * 1000)
    return step, before, after, total
