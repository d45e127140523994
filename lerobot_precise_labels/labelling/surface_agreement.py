"""Do the cameras agree on where the static scene is? A rig check that needs no tool.

Every camera of a tabletop rig sees the table. A camera whose depth scale is off by a few
tenths of a percent, or whose stored extrinsics are off, puts the table somewhere else than
the other cameras do: a depth scale 0.5% long moves it ~3 mm along the camera's rays at
0.6 m. The tool cannot always show this: when the cameras' errors happen to shift the tool the
same way, the multi-view fit is off by 5 mm while every camera's depth agrees with it
(docs/results/2026-12-24-depth_agreement.md, draws 2 and 5). The table shows it, with tens of
thousands of points per camera.

Per checked frame: the world points of each camera's pixels that are not the tool's colour
(every ``stride_px``-th pixel), the dominant plane of all cameras' points together (RANSAC,
``inlier_m``), and each camera's *surface offset*: the median signed distance of its own
inliers from that plane, less the median over cameras (the cameras' consensus is the
reference; a shift shared by every camera is not visible from the rig alone). A camera with
fewer than ``min_points`` on the plane has no offset. An episode's offsets are the median over
its checked frames; a camera beyond ``max_offset_m`` fails the check, and `label` flags the
episode's frames and names the camera (labelling/episode.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_precise_labels.camera_geometry import backproject_depth
from lerobot_precise_labels.checks import require_at_least


@dataclass
class SurfaceAgreementConfig:
    """``--labeller.surface_agreement.*``: do the cameras agree on the table's plane?"""

    enabled: bool = True
    # a camera whose share of the table lies farther than this from the cameras' consensus plane
    # fails the check (docs/results/2026-12-24-surface_agreement.md: what separates rigs whose
    # labels stay within 5 mm from those that do not)
    max_offset_m: float = 0.003
    inlier_m: float = 0.01  # a point this close to a candidate plane supports it
    stride_px: int = 4  # every stride-th pixel of each image, in both directions
    min_points: int = 300  # fewer inliers from a camera: no offset for it
    ransac_iterations: int = 200
    check_every_frames: int = 50  # frames 0, 50, 100, ... of an episode are checked (5 at most)
    max_checked_frames: int = 5

    def __post_init__(self):
        if self.max_offset_m <= 0 or self.inlier_m <= 0:
            raise ValueError(f"--labeller.surface_agreement: max_offset_m and inlier_m must be > 0, got "
                             f"{self.max_offset_m}, {self.inlier_m}")
        for name in ("stride_px", "min_points", "ransac_iterations", "check_every_frames", "max_checked_frames"):
            require_at_least(f"--labeller.surface_agreement.{name}", getattr(self, name), 1)

    def checked(self, frame_index: int) -> bool:
        every = self.check_every_frames
        return self.enabled and frame_index % every == 0 and frame_index // every < self.max_checked_frames


@dataclass(frozen=True)
class SurfaceAgreement:
    """One frame's (or an episode's) verdict: per camera in view order, the signed offset (m) of
    its part of the plane from the cameras' consensus (NaN: too few points on the plane) and its
    points on the plane; the plane's world normal (None: no plane seen by two cameras)."""

    offsets_m: tuple[float, ...]
    points: tuple[int, ...]
    normal: tuple[float, float, float] | None = None

    @property
    def measured(self) -> bool:
        return int(np.count_nonzero(np.isfinite(self.offsets_m))) >= 2

    def disagreeing(self, cfg: SurfaceAgreementConfig) -> list[int]:
        """The cameras beyond ``cfg.max_offset_m`` (in view order)."""
        off = np.asarray(self.offsets_m, dtype=np.float64)
        return [int(c) for c in np.flatnonzero(np.isfinite(off) & (np.abs(off) > cfg.max_offset_m))]

    def to_record(self) -> dict:
        return {"offsets_mm": [None if not np.isfinite(o) else round(1000 * float(o), 2) for o in self.offsets_m],
                "points": list(self.points), "normal": None if self.normal is None else [round(x, 4) for x in self.normal]}


def _camera_points(view, colour, stride: int, depth_range_m: tuple[float, float]) -> np.ndarray:
    """World points of every ``stride``-th pixel (both directions) that is not the tool's colour."""
    depth = view.depth_m[::stride, ::stride]
    keep = (depth > depth_range_m[0]) & (depth < depth_range_m[1])
    keep &= ~colour.contains(view.rgb[::stride, ::stride])  # the tool moves; the table does not
    K = np.array(view.K, dtype=np.float64)
    K[:2, :] /= stride  # pixel (u, v) of the strided image is (stride u, stride v) of the full one
    K[2, 2] = 1.0
    return backproject_depth(depth, K, view.camera_to_world, keep)


def _dominant_plane(points: np.ndarray, cfg: SurfaceAgreementConfig, rng: np.random.Generator):
    """(unit normal, offset) of the plane n.x = d with the most inliers among ``points``."""
    test = points[rng.choice(len(points), size=min(len(points), 6000), replace=False)]
    best, best_count = None, -1
    for _ in range(cfg.ransac_iterations):
        a, b, c = points[rng.choice(len(points), size=3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm
        count = int(np.count_nonzero(np.abs(test @ n - n @ a) < cfg.inlier_m))
        if count > best_count:
            best, best_count = (n, float(n @ a)), count
    if best is None:
        return None
    n, d = best
    for _ in range(2):  # least squares on the inliers: the consensus of every camera's points
        inl = points[np.abs(points @ n - d) < cfg.inlier_m]
        if len(inl) < 3:
            break
        centre = inl.mean(axis=0)
        n = np.linalg.svd(inl - centre, full_matrices=False)[2][-1]
        d = float(n @ centre)
    return (n, d) if n[2] >= 0 else (-n, -d)


def surface_agreement(views, colour, cfg: SurfaceAgreementConfig, depth_range_m: tuple[float, float],
                      seed: int = 0) -> SurfaceAgreement:
    """The cameras' surface offsets in one frame's ``views`` (``colour``: the tool's
    :class:`~lerobot_precise_labels.tool_colour.HsvColourRange`, whose pixels are left out)."""
    per_camera = [_camera_points(v, colour, cfg.stride_px, depth_range_m) for v in views]
    nan = tuple(float("nan") for _ in views)
    every = np.concatenate([p for p in per_camera if len(p)] or [np.zeros((0, 3))])
    if len(every) < 3 * cfg.min_points:
        return SurfaceAgreement(nan, tuple(0 for _ in views))
    plane = _dominant_plane(every, cfg, np.random.default_rng(seed))
    if plane is None:
        return SurfaceAgreement(nan, tuple(0 for _ in views))
    n, d = plane
    offsets, counts = [], []
    for p in per_camera:
        dist = p @ n - d if len(p) else np.zeros(0)
        dist = dist[np.abs(dist) < cfg.inlier_m]
        counts.append(len(dist))
        offsets.append(float(np.median(dist)) if len(dist) >= cfg.min_points else float("nan"))
    off = np.asarray(offsets)
    if np.count_nonzero(np.isfinite(off)) < 2:
        return SurfaceAgreement(nan, tuple(counts))
    off = off - np.nanmedian(off)
    return SurfaceAgreement(tuple(float(x) for x in off), tuple(counts), tuple(float(x) for x in n))


def episode_agreement(checks: list[SurfaceAgreement]) -> SurfaceAgreement | None:
    """The median per camera over an episode's checked frames (None: none measured)."""
    measured = [c for c in checks if c.measured]
    if not measured or len({len(c.offsets_m) for c in measured}) != 1:
        return None
    off = np.array([c.offsets_m for c in measured], dtype=np.float64)
    med = [float(np.median(col[np.isfinite(col)])) if np.isfinite(col).any() else float("nan") for col in off.T]
    pts = np.min(np.array([c.points for c in measured]), axis=0)
    return SurfaceAgreement(tuple(med), tuple(int(x) for x in pts), measured[0].normal)
