"""Label one episode: per-frame tool pose and opening -> state, action and quality columns.

``observation.state[t]`` = estimated pose + opening at t; ``action[t]`` = the setpoint that the
action rule (``LabellerConfig.action``, :mod:`~lerobot_precise_labels.labelling.rules`)
derives from the estimated trajectory + a gripper command derived from the estimated opening.

Gripper command rule (the person's intent, read off the fingers): the command is a state that
turns *close* (+1) where the fingers start to close (seen ``gripper_lead_frames`` ahead) and
*open* (-1) where they start to open (seen ``gripper_release_lead_frames`` ahead) or are fully
open, and holds in between. A gripper that holds an object stays closed until the fingers part;
releasing reads as open the release lead before they do (a released grip creeps before it
opens: :class:`~lerobot_precise_labels.labelling.rules.GripperLeads`). An episode that starts
with the fingers short of fully open and not opening starts closed (holding). Where the
episode ends within a lead, the motion of its last frames is taken to go on. The opening is
first median-filtered over ``opening_smoothing_frames`` (it removes single-frame noise and
keeps the fingers' ramps and steps where they are), and "moving" means a change over the lead
larger than ``gripper_noise_multiple`` times the episode's own noise on such changes (their
robust spread, :func:`motion_noise_m`), never less than ``gripper_motion_m``: on a noisy rig
the 1 mm threshold alone read depth noise as finger motion. An event counts only when the
fingers then travel ``gripper_event_travel_m`` (10 mm) its way within a few frames: an
estimate that creeps while the fingers hold still is not a release. Measured on lift/stack/square,
409 frames, ``structured_light`` + calibration error + self-calibration + world anchor
(``benchmarks/labeling.py``): agreement with the true commands 97.8% with the former rule
(one 2-frame lead, read frame by frame) -> 99.3%; clean depth 99.2% -> 99.8%.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace

import numpy as np

from lerobot_precise_labels.checks import require_at_least
from lerobot_precise_labels.contract import upgrade_labeller_record
from lerobot_precise_labels.geometry import rot6d_from_matrix
from lerobot_precise_labels.labelling.gripper_model import MAX_OPENING_M, panda_gripper_model
from lerobot_precise_labels.labelling.identity import (
    DepthAgreementConfig,
    IdentityCheckConfig,
    model_explained,
)
from lerobot_precise_labels.labelling.observe import CameraFrame, ToolPointsConfig, fuse_tool_views
from lerobot_precise_labels.labelling.rules import (
    ActionRuleConfig,
    GripperLeads,
    default_rule,
    rule_from_record,
    setpoints,
)
from lerobot_precise_labels.labelling.self_calibration import (
    CameraCorrection,
    SelfCalibrationConfig,
    apply_corrections,
)
from lerobot_precise_labels.labelling.smoothing import PoseSmoothingConfig, smooth_track
from lerobot_precise_labels.labelling.surface_agreement import (
    SurfaceAgreementConfig,
    episode_agreement,
    surface_agreement,
)
from lerobot_precise_labels.labelling.tracker import FrameEstimate, GripperTracker, TrackerConfig
from lerobot_precise_labels.tool_colour import DEFAULT_TOOL_RGBA, HsvColourRange


class LabellingError(ValueError):
    """An episode or dataset that cannot be labelled; the message says which and why."""


@dataclass
class LabellerConfig:
    # the painted tool's colour; None: the colour recorded with the dataset (its scene), else
    # the project's default paint. An explicit value always wins.
    tool_rgba: tuple[float, float, float, float] | None = None
    hue_tolerance_deg: float = 20.0  # +- around the tool colour's hue that counts as the tool
    min_saturation: float = 0.45
    min_value: float = 0.15
    erode_px: int = 0
    # depth range, workspace box and cluster that turn coloured pixels into the tool's points
    points: ToolPointsConfig = field(default_factory=ToolPointsConfig)
    model_spacing_m: float = 0.002
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    # every fit is checked the other way round too: the model's visible surface, seen from the
    # calibrated cameras, must be where the tool's colour and depth are (labelling/identity.py);
    # a fit of another object of the tool's colour is flagged instead of labelled
    identity: IdentityCheckConfig = field(default_factory=IdentityCheckConfig)
    # the same projection gives each camera's depth offset against the fit: a frame where one
    # camera sees the tool nearer or farther than the others is flagged (labelling/identity.py)
    depth_agreement: DepthAgreementConfig = field(default_factory=DepthAgreementConfig)
    # the cameras must agree on the table too: an episode where one camera puts the table's plane
    # elsewhere than the others (its depth scale or extrinsics are off) has every frame flagged,
    # even when the tool's fit hides it (labelling/surface_agreement.py)
    surface_agreement: SurfaceAgreementConfig = field(default_factory=SurfaceAgreementConfig)
    # refine each camera's extrinsics and depth scale from the tool before labelling
    # (labelling/self_calibration.py; `label` runs it once per dataset and stores the result)
    self_calibration: SelfCalibrationConfig = field(default_factory=SelfCalibrationConfig)
    # How action[t] is built from the estimated trajectory (--labeller.action.type=next_pose |
    # controller_inverse | fitted | ilc). The default is the rule benchmarks/executability.py found
    # best on the Panda (docs/results/2026-12-18-executability_n20.md); next_pose with frames=1 is the paper's rule.
    action: ActionRuleConfig = field(default_factory=default_rule)
    gripper_open_margin_m: float = 0.004  # "fully open" = within this of the maximum opening
    gripper_motion_m: float = 0.001  # smaller changes over a gripper lead are "not moving"
    # median window over the estimated opening, for the state and the gripper rule (1: none).
    # Measured (structured_light + calibration error + self-calibration, 409 frames): opening
    # error p95 2.24 -> 1.29 mm; the true openings move by at most 0.26 mm under it
    opening_smoothing_frames: int = 5
    # "moving" threshold in units of the noise on the opening's changes over a lead (0: off)
    gripper_noise_multiple: float = 5.0
    # a finger event counts only when the fingers then travel this far in its direction within
    # GRIPPER_CONFIRM_FRAMES after its lead (0: off): an estimated opening that creeps while the
    # grip holds (a thin object seen through noisy depth) is not a release, while a real grasp or
    # release of these tasks' objects moves the fingers 10 mm within a few frames. Objects wider
    # than the maximum opening less this cannot be seen grasped. The runs that set it:
    # docs/results/2026-12-17-executability_reruns.md
    gripper_event_travel_m: float = 0.01
    # local-polynomial smoother over the estimated pose track (labelling/smoothing.py)
    pose_smoothing: PoseSmoothingConfig = field(default_factory=PoseSmoothingConfig)

    def __post_init__(self):
        self.action.validate()
        if self.tool_rgba is not None:
            rgba = tuple(self.tool_rgba)
            if len(rgba) != 4 or not all(isinstance(c, int | float) and 0.0 <= c <= 1.0 for c in rgba):
                raise ValueError(f"--labeller.tool_rgba must be 4 numbers in [0, 1] (red, green, blue, alpha), "
                                 f"got {list(rgba)}")
        if not 0.0 < self.hue_tolerance_deg <= 180.0:
            raise ValueError(f"--labeller.hue_tolerance_deg must be in (0, 180], got {self.hue_tolerance_deg}")
        for name in ("min_saturation", "min_value"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"--labeller.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.opening_smoothing_frames < 1 or self.opening_smoothing_frames % 2 == 0:
            raise ValueError(f"--labeller.opening_smoothing_frames must be odd and >= 1, "
                             f"got {self.opening_smoothing_frames}")
        require_at_least("--labeller.gripper_noise_multiple", self.gripper_noise_multiple, 0)
        if not 0 <= self.gripper_event_travel_m < MAX_OPENING_M:
            raise ValueError(f"--labeller.gripper_event_travel_m must be in [0, {MAX_OPENING_M}), "
                             f"got {self.gripper_event_travel_m}")

    def to_record(self) -> dict:
        """JSON-ready parameters (the action rule with its ``type`` and, for ``fitted``, the model)."""
        record = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "action"}
        record = {k: (asdict(v) if is_dataclass(v) else v) for k, v in record.items()}
        record["action"] = self.action.to_record()
        return record

    @classmethod
    def from_record(cls, record: dict) -> LabellerConfig:
        """Inverse of :meth:`to_record`, for a record of any earlier form (the contract's one
        upgrade path, :func:`~lerobot_precise_labels.contract.upgrade_labeller_record`)."""
        d = upgrade_labeller_record(record)
        d["tracker"] = TrackerConfig.from_record(d["tracker"])
        d["points"] = ToolPointsConfig(**d["points"])
        d["self_calibration"] = SelfCalibrationConfig(**d["self_calibration"])
        d["identity"] = IdentityCheckConfig(**d["identity"])
        d["depth_agreement"] = DepthAgreementConfig(**d["depth_agreement"])
        d["surface_agreement"] = SurfaceAgreementConfig(**d["surface_agreement"])
        d["tool_rgba"] = None if d.get("tool_rgba") is None else tuple(d["tool_rgba"])
        d["action"] = rule_from_record(d["action"])
        d["pose_smoothing"] = PoseSmoothingConfig(**d["pose_smoothing"])
        return cls(**d)

    @property
    def resolved_tool_rgba(self) -> tuple[float, float, float, float]:
        return tuple(DEFAULT_TOOL_RGBA if self.tool_rgba is None else self.tool_rgba)

    def colour_range(self) -> HsvColourRange:
        return HsvColourRange.around_rgba(self.resolved_tool_rgba, hue_tolerance_deg=self.hue_tolerance_deg,
                                          min_saturation=self.min_saturation, min_value=self.min_value)


@dataclass
class EpisodeLabels:
    state: np.ndarray  # (T, 10) float32
    action: np.ndarray  # (T, 10) float32
    fitness: np.ndarray  # (T,)
    rmse_m: np.ndarray  # (T,)
    num_points: np.ndarray  # (T,)
    reinitialised: np.ndarray  # (T,) bool
    flagged: np.ndarray  # (T,) bool: no trustworthy estimate; the state repeats the nearest good one
    raw_state: np.ndarray | None = None  # (T, 10) float32: the same before the temporal smoothers
    # (P, 3) float32, one ``RefinementPass.as_row()`` per refinement pass of the action rule (ilc; none for the window
    # filters): the simulated arm's tracking error, position median and p95 (mm), rotation median (deg)
    refinement: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    # (T, C) float32: per frame and camera, the median observed - model depth of the tool (NaN: not
    # measured); labelling/identity.py. Empty for labels not tracked from views
    camera_depth_offset_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.float32))
    depth_disagreement: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (T,): flagged, cameras disagree
    # (C,) float32: per camera, its part of the table's plane against the cameras' consensus (m; NaN:
    # not measured), labelling/surface_agreement.py; (T,) bool: flagged because a camera is beyond
    # the bound (every frame of such an episode). Empty for labels not tracked from views
    surface_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    surface_disagreement: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    # (T,) int32: voxels of the tool's colour outside the tool's radius (observe.FusedTool); (T, C)
    # the same per camera, in points; (T, 3) the anchoring cluster's centre (NaN: none). Empty for
    # labels not tracked from views
    colour_elsewhere_voxels: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    tool_voxels: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # (T,) the tool's own
    colour_elsewhere_by_camera: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int32))
    tool_centre_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))


# frames after a finger event's lead within which the fingers must travel
# ``LabellerConfig.gripper_event_travel_m``: a grasp or release of these tasks' objects moves them
# 10 mm within a few frames
GRIPPER_CONFIRM_FRAMES = 10


def motion_noise_m(change_m: np.ndarray) -> float:
    """Robust spread (1.4826 x MAD) of an opening's changes over one window length, frame by
    frame: the rig's noise floor on finger motion at that time scale, without ground truth. Most
    frames of an episode the fingers are still, so the spread is the noise's; unlike a spread
    per frame it includes noise that is correlated over the window (measured, lift with
    ``structured_light`` + calibration error + self-calibration + anchor: a held grip's estimate
    wandered 1.8 mm over 5 frames against a per-frame spread of 0.28 mm)."""
    d = np.asarray(change_m, dtype=np.float64)
    return float(1.4826 * np.median(np.abs(d - np.median(d)))) if len(d) else 0.0


def _window_change(o: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(change, end value) of ``o`` over the ``frames``-frame window starting at each t; where
    the episode ends sooner, over its last ``frames`` frames (the motion last seen goes on)."""
    n = len(o)
    if frames == 0 or n < 2:
        return np.zeros(n), o
    t = np.arange(n)
    end, start = np.minimum(t + frames, n - 1), np.maximum(np.minimum(t, n - 1 - frames), 0)
    return o[end] - o[start], o[end]


def _travel(o: np.ndarray, frames: int, sign: float) -> tuple[np.ndarray, np.ndarray]:
    """(largest travel of ``o`` in the direction ``sign`` over the next ``frames`` frames from
    each t, whether that window runs past the episode's end)."""
    n = len(o)
    ahead = np.minimum(np.arange(n)[:, None] + np.arange(frames + 1)[None], n - 1)
    return np.max(sign * (o[ahead] - o[:, None]), axis=1), np.arange(n) + frames > n - 1


def gripper_commands(opening_m: np.ndarray, leads: GripperLeads | None = None, open_margin_m: float = 0.004,
                     motion_m: float = 0.001, smoothing_frames: int = 5, noise_multiple: float = 5.0,
                     travel_m: float = 0.01) -> np.ndarray:
    """-1 (open) / +1 (close) per frame from an opening trajectory; see the module docstring."""
    leads = leads or GripperLeads()
    raw = np.asarray(opening_m, dtype=np.float64)
    from scipy.ndimage import median_filter
    o = median_filter(raw, size=smoothing_frames, mode="nearest") if smoothing_frames > 1 else raw
    close_change, close_future = _window_change(o, leads.close_frames)
    release_change, _ = _window_change(o, leads.release_frames)
    closing = close_change < -max(motion_m, noise_multiple * motion_noise_m(close_change))
    opening = release_change > max(motion_m, noise_multiple * motion_noise_m(release_change))
    if travel_m > 0:  # a real event goes on: the fingers travel, a creeping estimate does not
        for moving, frames, sign in ((closing, leads.close_frames, -1.0), (opening, leads.release_frames, 1.0)):
            travel, cut = _travel(o, frames + GRIPPER_CONFIRM_FRAMES, sign)
            moving &= (travel >= travel_m) | cut  # cut by the episode's end: the motion is taken to go on
    fully_open = close_future >= MAX_OPENING_M - open_margin_m
    # the command is a state: it changes where the fingers start closing (close) or start
    # opening or are fully open (open), and holds between those events, so a still grip whose
    # estimate wanders under the threshold keeps its command (measured: a per-frame rule read
    # a slow final approach to fully open as a held grip on 3 of 409 noisy frames)
    event = np.where(closing, 1.0, np.where(opening | fully_open, -1.0, 0.0))
    if len(event) and event[0] == 0:  # short of fully open and still: it starts holding, closed
        event[0] = 1.0
    last = np.maximum.accumulate(np.where(event != 0, np.arange(len(event)), 0))
    return event[last]


def label_episode(frames: Iterable[list[CameraFrame]], config: LabellerConfig | None = None,
                  episode_name: str = "episode",
                  corrections: list[CameraCorrection] | None = None) -> EpisodeLabels:
    """``corrections``: per-camera calibration corrections (from self-calibration) applied to
    every frame's views."""
    cfg = config or LabellerConfig()
    colour = cfg.colour_range()
    tracker = GripperTracker(panda_gripper_model(cfg.model_spacing_m), cfg.tracker)
    depth_range = (cfg.points.depth_min_m, cfg.points.depth_max_m)
    estimates, offsets, disagreement, not_the_tool, fused_record = [], [], [], 0, []
    checked = cfg.identity.enabled or cfg.depth_agreement.enabled
    surface_checks = []
    for index, views in enumerate(frames):
        views = apply_corrections(views, corrections)
        if cfg.surface_agreement.checked(index):
            surface_checks.append(surface_agreement(views, colour, cfg.surface_agreement, depth_range, seed=index))
        fused = fuse_tool_views(views, colour, erode_px=cfg.erode_px, points=cfg.points)
        fused_record.append(fused)
        estimate = tracker.update(fused.points)
        offsets.append(np.full(len(views), np.nan, np.float32))
        disagreement.append(False)
        if checked and not estimate.flagged:
            verdict = model_explained(views, colour,
                                      estimate.world_from_tool, estimate.opening_m, tracker.model, cfg.identity,
                                      depth_range)
            offsets[-1][:] = verdict.camera_offset_m
            if cfg.identity.enabled and not verdict.passes(cfg.identity):
                estimate = replace(estimate, flagged=True)
                not_the_tool += 1
            elif cfg.depth_agreement.disagrees(verdict):
                estimate = replace(estimate, flagged=True)
                disagreement[-1] = True
        estimates.append(estimate)
    if not estimates:
        raise LabellingError(f"{episode_name}: no frames")
    good = np.array([not e.flagged for e in estimates])
    if not good.any() and not_the_tool:
        raise LabellingError(
            f"{episode_name}: what has the tool's colour rgba={tuple(cfg.resolved_tool_rgba)} is not the gripper: "
            f"in {not_the_tool} of {len(estimates)} frames the fitted model's visible surface is not where the "
            f"cameras see that colour (fewer than {cfg.identity.min_explained:.0%} of its samples explained). "
            "Check --labeller.tool_rgba against the painted tool, and that no other object in view has its colour")
    if not good.any() and any(disagreement):
        raise LabellingError(
            f"{episode_name}: the cameras disagree on the tool's depth in every frame where it was fitted "
            f"({sum(disagreement)} of {len(estimates)} frames; {camera_offsets_text(np.stack(offsets))}). "
            "Enable self-calibration (--labeller.self_calibration.enabled=true) or recalibrate the cameras")
    if not good.any():
        most = max(e.num_points for e in estimates)
        raise LabellingError(
            f"{episode_name}: the tool was never found (at most {most} points of its colour "
            f"rgba={tuple(cfg.resolved_tool_rgba)} in a frame; need {cfg.tracker.min_tool_points} and a good fit)"
        )
    labels = labels_from_estimates(estimates, cfg)
    if len({len(o) for o in offsets}) == 1:  # a rig whose camera count changes mid-episode keeps none
        labels.camera_depth_offset_m = np.stack(offsets).astype(np.float32)
    labels.depth_disagreement = np.array(disagreement)
    surface = episode_agreement(surface_checks)
    if surface is not None:
        labels.surface_offset_m = np.array(surface.offsets_m, np.float32)
        labels.surface_disagreement = np.full(len(estimates), bool(surface.disagreeing(cfg.surface_agreement)))
        # the numbers stay as tracked: the flag says they may be wrong, it does not hide them
        labels.flagged = labels.flagged | labels.surface_disagreement
    labels.colour_elsewhere_voxels = np.array([f.elsewhere_voxels for f in fused_record], np.int32)
    labels.tool_voxels = np.array([f.tool_voxels for f in fused_record], np.int32)
    labels.tool_centre_m = np.stack([f.centre_m for f in fused_record]).astype(np.float32)
    if len({len(f.elsewhere_by_camera) for f in fused_record}) == 1:
        labels.colour_elsewhere_by_camera = np.stack([f.elsewhere_by_camera for f in fused_record]).astype(np.int32)
    return labels


# A frame shows a second object of the tool's colour when this many voxels (4 mm) of that colour
# lie outside the tool's radius, and at least this share of the tool's own (about 2,000 voxels in
# the simulated rig): specks and edge pixels come to at most 27 voxels a frame on clean lift and
# square episodes, while a 4 cm cube shows a few hundred.
ELSEWHERE_MIN_VOXELS = 60
ELSEWHERE_MIN_SHARE = 0.05
# The tool moves in a demonstration: an anchoring cluster whose centre stays this close to its
# median over a whole episode of at least 5 s is a static object of the tool's colour (or no
# demonstration); a short clip may hold a still tool (a demonstration's first second often does).
STATIC_CLUSTER_M = 0.01
STATIC_MIN_FRAMES = 100


@dataclass
class ColourElsewhere:
    """What an episode's colour masks say beyond the tracked tool (``colour_report``)."""

    frames: list[int]  # frames with a second object of the tool's colour
    cameras: list[int]  # the cameras that see most of it
    largest_voxels: int  # its largest size seen, in voxels
    static: bool  # the tracked cluster never moved

    @property
    def suspicious(self) -> bool:
        return bool(self.frames) or self.static

    def text(self, episode_name: str, camera_names: list[str] | None = None) -> str:
        def name(c: int) -> str:
            return camera_names[c] if camera_names and c < len(camera_names) else f"camera {c}"

        said = []
        if self.frames:
            shown = ", ".join(map(str, self.frames[:8])) + (" ..." if len(self.frames) > 8 else "")
            said.append(f"a second object of the tool's colour ({self.largest_voxels} voxels of 4 mm at most) is in "
                        f"view in {len(self.frames)} frames ({shown}), seen by {', '.join(map(name, self.cameras))}")
        if self.static:
            said.append(f"the cluster of the tool's colour never moved more than {STATIC_CLUSTER_M * 100:.0f} cm")
        return (f"{episode_name}: " + "; ".join(said) + ". The frames where the fit is not the gripper are flagged "
                "(the identity check); check that nothing else in view has the tool's colour (look at those "
                "frames; --labeller.tool_rgba; simulated scenes: `lerobot-precise-labels check-colour`)")


def colour_report(record) -> ColourElsewhere:
    """An episode's second-object and static-cluster verdict from its per-frame colour record
    (an :class:`EpisodeLabels`, or the dict of its arrays that `label`'s label files hold)."""
    get = record.get if isinstance(record, dict) else (lambda k, d=None: getattr(record, k, d))
    elsewhere = np.asarray(get("colour_elsewhere_voxels", np.zeros(0)))
    if elsewhere.size == 0:
        return ColourElsewhere([], [], 0, False)
    tool = np.asarray(get("tool_voxels", np.zeros(0)))
    tool = tool if len(tool) == len(elsewhere) else np.zeros(len(elsewhere))
    frames = np.flatnonzero(elsewhere >= np.maximum(ELSEWHERE_MIN_VOXELS, ELSEWHERE_MIN_SHARE * tool))
    by_camera = np.asarray(get("colour_elsewhere_by_camera", np.zeros((0, 0))))
    cameras: list[int] = []
    if len(frames) and by_camera.ndim == 2 and by_camera.shape[0] == len(elsewhere):
        seen = by_camera[frames].sum(axis=0)
        cameras = [int(c) for c in np.flatnonzero(seen >= 0.25 * seen.max())] if seen.max() > 0 else []
    centres = np.asarray(get("tool_centre_m", np.zeros((0, 3))), np.float64).reshape(-1, 3)
    centres = centres[np.all(np.isfinite(centres), axis=1)]
    static = bool(len(centres) >= STATIC_MIN_FRAMES and
                  np.max(np.linalg.norm(centres - np.median(centres, axis=0), axis=1)) < STATIC_CLUSTER_M)
    return ColourElsewhere([int(f) for f in frames], cameras, int(elsewhere.max()), static)


def camera_offsets_text(offsets_m: np.ndarray, names: list[str] | None = None) -> str:
    """ "camera 0 +4.1 mm, camera 1 -0.3 mm": each camera's median depth offset over the frames
    (``EpisodeLabels.camera_depth_offset_m``)."""
    out = []
    for c in range(offsets_m.shape[1] if offsets_m.ndim == 2 else 0):
        col = offsets_m[:, c][np.isfinite(offsets_m[:, c])]
        name = names[c] if names and c < len(names) else f"camera {c}"
        out.append(f"{name} {np.median(col) * 1000:+.1f} mm" if len(col) else f"{name} not measured")
    return ", ".join(out) or "no camera measured"


def labels_from_ground_truth(true_state: np.ndarray, config: LabellerConfig | None = None) -> EpisodeLabels:
    """The same label construction applied to the simulator's true tool states (T, 10).

    A control for experiments: a policy trained on these labels differs from one trained on
    the estimated labels only by the estimation error.
    """
    return labels_from_estimates(estimates_from_states(true_state), config or LabellerConfig())


def estimates_from_states(states: np.ndarray, quality: dict[str, np.ndarray] | None = None) -> list[FrameEstimate]:
    """Per-frame estimates from (T, 10) states (pose + opening) and, optionally, the quality
    columns of a labelled dataset (``fitness``, ``rmse_m``, ``num_points``, ``reinitialised``,
    ``flagged``); without them every frame is a perfect, unflagged fit."""
    from lerobot_precise_labels.geometry import matrix_from_rot6d

    states = np.asarray(states, dtype=np.float64)
    n = len(states)
    q = quality or {"fitness": np.ones(n), "rmse_m": np.zeros(n), "num_points": np.zeros(n, int),
                    "reinitialised": np.zeros(n, bool), "flagged": np.zeros(n, bool)}
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, :3, :3], T[:, :3, 3] = matrix_from_rot6d(states[:, 3:9]), states[:, :3]
    return [FrameEstimate(T[i], float(states[i, 9]), float(q["fitness"][i]), float(q["rmse_m"][i]),
                          int(q["num_points"][i]), bool(q["reinitialised"][i]), bool(q["flagged"][i]))
            for i in range(n)]


def labels_from_estimates(estimates: list[FrameEstimate], cfg: LabellerConfig) -> EpisodeLabels:
    """State, action and quality columns from per-frame estimates (see the module docstring)."""
    good = np.array([not e.flagged for e in estimates])
    # Flagged frames repeat the nearest good estimate (and stay flagged in the quality columns).
    good_idx = np.flatnonzero(good)
    nearest = good_idx[np.clip(np.searchsorted(good_idx, np.arange(len(estimates))), 0, len(good_idx) - 1)]
    poses = np.stack([estimates[i].world_from_tool for i in nearest])
    raw_opening = np.array([estimates[i].opening_m for i in nearest])
    raw_state = np.concatenate([poses[:, :3, 3], rot6d_from_matrix(poses[:, :3, :3]), raw_opening[:, None]], axis=1)
    pos, rot = smooth_track(poses[:, :3, 3], poses[:, :3, :3], cfg.pose_smoothing)
    w = cfg.opening_smoothing_frames
    from scipy.ndimage import median_filter
    opening = median_filter(raw_opening, size=w, mode="nearest") if w > 1 and len(raw_opening) >= w else raw_opening
    state = np.concatenate([pos, rot6d_from_matrix(rot), opening[:, None]], axis=1).astype(np.float32)
    goal_pos, goal_rot = setpoints(pos, rot, cfg.action)
    grip = gripper_commands(raw_opening, cfg.action.gripper_leads(), cfg.gripper_open_margin_m, cfg.gripper_motion_m,
                            cfg.opening_smoothing_frames, cfg.gripper_noise_multiple, cfg.gripper_event_travel_m)
    action = np.concatenate([goal_pos, rot6d_from_matrix(goal_rot), grip[:, None]], axis=1)
    action, passes = cfg.action.refine(action, pos, rot)
    return EpisodeLabels(
        state=state, action=action.astype(np.float32),
        fitness=np.array([e.fitness for e in estimates], dtype=np.float32),
        rmse_m=np.array([e.rmse_m for e in estimates], dtype=np.float32),
        num_points=np.array([e.num_points for e in estimates], dtype=np.int64),
        reinitialised=np.array([e.reinitialised for e in estimates]),
        flagged=~good,
        raw_state=raw_state.astype(np.float32),
        refinement=np.array([p.as_row() for p in passes], dtype=np.float32).reshape(-1, 3),
        depth_disagreement=np.zeros(len(estimates), bool),
    )


def dataset_camera_frames(dataset, episode_index: int, frame_indices: Iterable[int] | None = None):
    """Yield each frame's reconstruction views (RGB, depth in m, calibration) from a dataset.

    ``dataset`` must be a LeRobotDataset opened with ``depth_output_unit="m"``. Cameras are RGB +
    depth pairs in our naming (``observation.depth.<cam>``) or lerobot-record's
    (``observation.images.<cam>_depth``), calibrated by the converter or by ``calibrate``; views
    whose calibration has lens distortion are undistorted to the pinhole K.
    """
    from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras, undistort_views

    feats = dataset.meta.features
    pairs = dataset_cameras(feats)
    if not pairs:
        raise LabellingError(f"{dataset.root}: no RGB + depth camera pairs (observation.images.<cam> with "
                             f"observation.depth.<cam> or observation.images.<cam>_depth)")
    calibration = {}
    for cam, (rgb, depth) in pairs.items():
        cal = (feats[rgb].get("info") or {}).get("calibration") or (feats[depth].get("info") or {}).get("calibration")
        if cal is None:
            raise LabellingError(f"{dataset.root}: camera {cam!r} has no calibration; attach it with "
                                 f"`lerobot-precise-labels calibrate --root={dataset.root} --calibration=rig.yaml`")
        if cal.get("camera_to_world") is None:
            raise LabellingError(f"{dataset.root}: camera {cam!r} is not world-mounted (no camera_to_world)")
        calibration[cam] = (np.asarray(cal["K"], dtype=np.float64), np.asarray(cal["camera_to_world"], dtype=np.float64),
                            cal.get("distortion"))
    if dataset.depth_output_unit != "m":
        raise LabellingError("open the dataset with depth_output_unit='m' (millimetre read-back is rounded)")
    ep = dataset.meta.episodes[episode_index]
    start, stop = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
    rows = list(range(stop - start) if frame_indices is None else frame_indices)
    keys = [k for pair in pairs.values() for k in pair]
    if all(k in dataset.meta.video_keys for k in keys) and all(b >= a for a, b in zip(rows, rows[1:], strict=False)):
        streams = _episode_video_streams(dataset, episode_index, keys, rows)
        items = ({k: next(streams[k]) for k in keys} for _ in rows)
    else:  # frames stored as images, or an unordered request: LeRobot's item read
        depth_keys = {d for _, d in pairs.values()}
        items = (_item_views(dataset[start + i], keys, depth_keys) for i in rows)
    for item in items:
        views = []
        for c, (rgb_k, depth_k) in pairs.items():
            K, T, dist = calibration[c]
            rgb, depth = item[rgb_k], item[depth_k]
            if dist is not None and np.any(dist):
                rgb, depth = undistort_views(rgb, depth, K, dist)
            views.append(CameraFrame(rgb=rgb, depth_m=depth, K=K, camera_to_world=T))
        yield views


def _item_views(item: dict, keys: list[str], depth_keys: set[str]) -> dict[str, np.ndarray]:
    """A LeRobot item's RGB (float CHW in [0, 1]) and depth (1HW, m) as uint8 HWC / float32 HW."""
    return {k: item[k].numpy()[0] if k in depth_keys else
            (item[k].permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8) for k in keys}


def _episode_video_streams(dataset, episode_index: int, keys: list[str], rows: list[int]) -> dict:
    """Per video key, an iterator over the wanted frames, decoded once per episode
    (labelling/video_frames.py says why not the item read). Depth is dequantised as LeRobot's
    reader does it (its torch path, so the metres are bit-identical)."""
    import torch
    from lerobot.configs import DepthEncoderConfig
    from lerobot.datasets.depth_utils import dequantize_depth

    from lerobot_precise_labels.labelling.video_frames import (
        EpisodeFrameError,
        decode_episode_frames,
        episode_video,
    )

    def stream(key: str):
        video = episode_video(dataset, episode_index, key)
        frames = decode_episode_frames(video, rows, dataset.tolerance_s)
        if not video.is_depth:
            yield from frames
            return
        enc = DepthEncoderConfig.from_video_info(dataset.meta.features[key].get("info"))
        for codes in frames:
            yield dequantize_depth(torch.from_numpy(codes), depth_min=enc.depth_min, depth_max=enc.depth_max,
                                   shift=enc.shift, use_log=enc.use_log,
                                   output_unit=dataset.depth_output_unit).numpy()[0]

    def checked(key: str):
        try:
            yield from stream(key)
        except EpisodeFrameError as e:
            raise LabellingError(f"{dataset.root}: {key}: {e}") from e

    return {k: checked(k) for k in keys}
