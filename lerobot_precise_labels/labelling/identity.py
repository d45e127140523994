"""Is the fitted object the gripper? The model must explain the observation *and* the
observation must explain the model.

The tracker's fitness asks one way: are the observed tool-coloured points on the model? A
smaller object of the tool's colour (the lift cube labelled with the cube's red) fits inside the
gripper model with a fitness near 1, so fitness alone gives a confident wrong label. This
module asks the other way: seen from each calibrated camera at the fitted pose and opening, is
the gripper model's visible surface where that camera sees a tool-coloured surface?

Per camera, each model sample facing the camera is projected into the view and compared with
the observed depth at its pixel:

- at the surface (a depth within ``depth_tolerance_m`` in the pixel's neighbourhood,
  ``neighbourhood_px`` around it):
  explained if a pixel of that neighbourhood has the tool's colour,
  unexplained otherwise;
- in front of every depth of that neighbourhood by more than the tolerance: the camera sees
  through where the model claims a surface (free space): unexplained;
- otherwise hidden by something else (an object, the arm) or on a depth edge: no evidence.

The frame's *explained fraction* is explained / (explained + unexplained) over all cameras; a
fit below ``min_explained`` is flagged. Frames where fewer than ``min_evidence_points`` model
samples give evidence (the tool nearly hidden) get no verdict from this test.

The same projection gives each camera's *depth offset*: the median of (observed depth - model
depth) over its explained samples whose own pixel holds the tool. The fit is a compromise
between the cameras, so a camera whose depth scale or extrinsics are off shows a signed offset
that the others do not (labelling/episode.py flags such frames and names the camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class IdentityCheckConfig:
    """``--labeller.identity.*``: the model-explained-by-observation test of every fit."""

    enabled: bool = True
    # a right fit of the gripper explains 0.90-1.0 of its visible model samples, on clean depth
    # and under the structured_light, stereo and tof sensor models; the lift cube fitted as the
    # gripper 0.15-0.69 (docs/results/2026-12-23-identity_check.md)
    min_explained: float = 0.8
    depth_tolerance_m: float = 0.01  # +- around the observed depth that counts as "at the surface"
    # a sample's pixel and those within this many pixels are its evidence: silhouette pixels of
    # thin fingers blend with the background in colour and depth
    neighbourhood_px: int = 1
    max_model_points: int = 1500  # model samples tested per camera (evenly strided)
    min_evidence_points: int = 30  # fewer model samples with evidence: no verdict
    min_offset_points: int = 20  # fewer samples on a camera's tool pixels: no depth offset for it

    def __post_init__(self):
        if not 0.0 <= self.min_explained <= 1.0:
            raise ValueError(f"--labeller.identity.min_explained must be in [0, 1], got {self.min_explained}")
        if self.depth_tolerance_m <= 0 or self.neighbourhood_px < 0 or self.max_model_points < 1 \
                or self.min_evidence_points < 1 or self.min_offset_points < 1:
            raise ValueError("--labeller.identity: depth_tolerance_m must be > 0, neighbourhood_px >= 0, "
                             "max_model_points, min_evidence_points and min_offset_points >= 1")


@dataclass
class DepthAgreementConfig:
    """``--labeller.depth_agreement.*``: do the cameras agree on the tool's depth? A camera whose
    depth scale or extrinsics are off sees the fitted tool nearer or farther than the fit: a
    frame with a camera's median offset (observed - model depth, ``IdentityVerdict.camera_offset_m``)
    beyond ``max_camera_offset_m`` is flagged, and `label` names the camera and suggests
    self-calibration."""

    enabled: bool = True
    max_camera_offset_m: float = 0.003

    def __post_init__(self):
        if self.max_camera_offset_m <= 0:
            raise ValueError(f"--labeller.depth_agreement.max_camera_offset_m must be > 0, "
                             f"got {self.max_camera_offset_m}")

    def disagrees(self, verdict: IdentityVerdict) -> bool:
        offsets = np.abs(np.asarray(verdict.camera_offset_m, dtype=np.float64))
        return bool(self.enabled and np.any(offsets[np.isfinite(offsets)] > self.max_camera_offset_m))


@dataclass(frozen=True)
class IdentityVerdict:
    explained_fraction: float  # NaN: no verdict (too little evidence)
    evidence_points: int
    per_camera: tuple[tuple[int, int], ...]  # (explained, unexplained) per camera, in view order
    # per camera, in view order: median observed - model depth (m) of the samples on the tool's own
    # pixels, NaN with fewer than ``min_offset_points`` of them
    camera_offset_m: tuple[float, ...] = ()

    def passes(self, cfg: IdentityCheckConfig) -> bool:
        return not (self.evidence_points >= cfg.min_evidence_points and self.explained_fraction < cfg.min_explained)


def model_explained(views, colour, world_from_tool: np.ndarray, opening_m: float, model,
                    cfg: IdentityCheckConfig, depth_range_m: tuple[float, float]) -> IdentityVerdict:
    """The explained fraction of the model posed at ``world_from_tool`` / ``opening_m`` in ``views``;
    ``colour`` is the tool's :class:`~lerobot_precise_labels.tool_colour.HsvColourRange`. Only the
    pixels the samples land on are tested for colour, not whole images."""
    pts, nrm = model.points(opening_m)
    stride = max(1, int(np.ceil(len(pts) / cfg.max_model_points)))
    pts, nrm = pts[::stride], nrm[::stride]
    R, t = world_from_tool[:3, :3], world_from_tool[:3, 3]
    pw, nw = pts @ R.T + t, nrm @ R.T
    per_camera, offsets, explained, unexplained = [], [], 0, 0
    r = cfg.neighbourhood_px
    du, dv = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
    for view in views:
        cam_from_world = np.linalg.inv(view.camera_to_world)
        pc = pw @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
        nc = nw @ cam_from_world[:3, :3].T
        z = pc[:, 2]
        facing = (z > 1e-3) & (np.einsum("ij,ij->i", pc, nc) < 0)
        h, w = view.depth_m.shape
        u = np.rint(view.K[0, 0] * pc[:, 0] / np.where(facing, z, 1.0) + view.K[0, 2]).astype(np.int64)
        v = np.rint(view.K[1, 1] * pc[:, 1] / np.where(facing, z, 1.0) + view.K[1, 2]).astype(np.int64)
        inside = facing & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        u, v, z = u[inside], v[inside], z[inside]
        # each pixel's neighbourhood: a silhouette pixel's depth (background, or a flying pixel
        # between the two) next to the tool's is no evidence of free space
        nu = np.clip(u[:, None] + du.ravel()[None], 0, w - 1)
        nv = np.clip(v[:, None] + dv.ravel()[None], 0, h - 1)
        d = view.depth_m[nv, nu]
        valid = np.isfinite(d) & (d > depth_range_m[0]) & (d < depth_range_m[1])
        seen = valid.any(axis=1)
        near = (valid & (np.abs(d - z[:, None]) <= cfg.depth_tolerance_m)).any(axis=1)
        nearest_m = np.where(valid, d, np.inf).min(axis=1)
        free = seen & ~near & (z < nearest_m - cfg.depth_tolerance_m)
        coloured = colour.contains(view.rgb[nv, nu]).any(axis=1)
        e = int(np.count_nonzero(near & coloured))
        x = int(np.count_nonzero(free) + np.count_nonzero(near & ~coloured))
        per_camera.append((e, x))
        # the sample's own pixel: the neighbourhood's choice of the nearest depth would pull the
        # offset towards zero
        own = view.depth_m[v, u]
        on_tool = near & np.isfinite(own) & (np.abs(own - z) <= cfg.depth_tolerance_m) & colour.contains(view.rgb[v, u])
        offsets.append(float(np.median(own[on_tool] - z[on_tool])) if np.count_nonzero(on_tool) >= cfg.min_offset_points
                       else float("nan"))
        explained += e
        unexplained += x
    evidence = explained + unexplained
    fraction = explained / evidence if evidence else float("nan")
    return IdentityVerdict(float(fraction), int(evidence), tuple(per_camera), tuple(offsets))
