"""Frame-to-frame registration of the gripper model to the observed tool points.

Direction matters: the *observed* points are registered onto the model (scene -> model, then
inverted). The model includes surfaces no camera sees; registering the model onto the scene
lets those unseen surfaces drag the fit (measured before this project: 8.1 mm vs 1.6 mm
median). Point-to-plane ICP uses the model's mesh normals.

Per frame: a wide 1-D search of the opening at the previous pose, then an articulated ICP
(pose and opening together: the fingers slide along the tool x axis) seeded by the previous
pose, on tabulated nearest model samples with Huber-weighted residuals. When the fit is poor
(fitness or RMSE), or on a first frame, the tracker re-initialises: first from the observed
cloud's principal axes (four candidate rotations, tens of milliseconds), then, when none of
those fits, by global registration (FPFH + RANSAC, hundreds), each followed by ICP. A frame
that stays poor is flagged. The half-turn symmetry about the approach axis is resolved
by continuity with the previous pose, and on the first frame (or after a loss with no
history) by the convention that the tool's x axis points to world +y or sideways, which is
where both arms start.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import asdict, dataclass, field

import numpy as np

from lerobot_precise_labels.contract import upgrade_tracker_record
from lerobot_precise_labels.labelling.gripper_model import MAX_OPENING_M, GripperModel
from lerobot_precise_labels.labelling.nearest_grid import NearestSampleGrid
from lerobot_precise_labels.lazy import lazy_module

icp_kernels = lazy_module("lerobot_precise_labels.labelling.icp_kernels")  # numba: compiled on first use

_HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0])


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(f"--labeller.tracker.{message}")


@dataclass
class IcpCriteria:
    """The articulated ICP (pose and opening together): correspondences, weights, stopping."""

    max_correspondence_m: float = 0.008
    max_iterations: int = 30
    # ICP steps use at most this many observed points (evenly strided); quality uses all
    max_points: int = 2000
    # Huber scale of the ICP residuals: 0.5 mm halved the position error under depth noise
    # (flying pixels) and kept the opening's gripper-command agreement at 97.5 per cent
    huber_m: float = 0.0005
    opening_damping: float = 1e-3  # an unseen finger keeps the opening
    min_correspondences: int = 7  # the seven unknowns
    # a step below all three ends the iterations. Under structured_light depth noise the
    # correspondences keep switching and the steps never fell below 1 um / 1e-5 rad: 70 per cent of the
    # frames ran all 30 iterations (240 frames of 2 lift episodes, throwaway script). 30 um /
    # 3e-4 rad: median iterations 30 -> 16 there and 7 -> 4 on clean depth, position error the
    # same (clean 0.030 -> 0.029 mm median, p95 0.055 both; noisy 2.60 -> 2.62 mm, p95 3.97 ->
    # 3.95); 100 um moved the noisy p95 to 4.20 mm
    converged_rotation_rad: float = 3e-4
    converged_translation_m: float = 3e-5
    converged_opening_m: float = 3e-5
    # A step pointing the way the previous one did (cosine above min_cosine) and at least
    # min_ratio of its length is a slow linear approach (most residuals beyond the Huber scale,
    # as under depth noise) and is scaled by over_relaxation (1 turns it off). On 411
    # structured_light ICP calls (lift, square, stack, 150 frames each) the iterations went
    # 5,892 -> 4,083 and the position error stayed 2.247 -> 2.246 mm median, 5.69 -> 5.70 p95;
    # on the same clean frames 2,137 -> 2,060 iterations, 0.028 mm median both (throwaway
    # script, iteration counts). 2.5 instead of 1.9: 3,788 structured_light iterations but 3
    # calls at the cap; relaxing every aligned step (no ratio test) added iterations on clean depth.
    over_relaxation: float = 1.9
    over_relaxation_min_cosine: float = 0.5
    over_relaxation_min_ratio: float = 0.5

    def __post_init__(self):
        _require(self.max_correspondence_m > 0 and self.huber_m > 0, "icp.max_correspondence_m and .huber_m must be > 0")
        _require(self.max_iterations >= 1, f"icp.max_iterations must be >= 1, got {self.max_iterations}")
        _require(self.max_points >= self.min_correspondences >= 7,
                 f"icp.max_points >= icp.min_correspondences >= 7 (the unknowns) does not hold: "
                 f"{self.max_points}, {self.min_correspondences}")
        _require(1.0 <= self.over_relaxation < 2.0 and -1.0 <= self.over_relaxation_min_cosine < 1.0
                 and 0.0 <= self.over_relaxation_min_ratio,
                 f"icp.over_relaxation must be in [1, 2), icp.over_relaxation_min_cosine in [-1, 1) and "
                 f"icp.over_relaxation_min_ratio >= 0, got {self.over_relaxation}, "
                 f"{self.over_relaxation_min_cosine}, {self.over_relaxation_min_ratio}")

    def kernel_criteria(self, max_opening_m: float) -> tuple:
        """The compiled loop's ``criteria`` tuple (icp_kernels.articulated_icp), in its order."""
        return (int(self.max_iterations), float(self.max_correspondence_m), float(self.huber_m),
                int(self.min_correspondences), float(self.opening_damping), float(self.converged_rotation_rad),
                float(self.converged_translation_m), float(self.converged_opening_m), float(max_opening_m),
                float(self.over_relaxation), float(self.over_relaxation_min_cosine),
                float(self.over_relaxation_min_ratio))


@dataclass
class OpeningSearch:
    """The 1-D search of the opening at a fixed pose, before the articulated ICP."""

    start_m: float = 0.04  # the opening assumed before the first frame
    # candidates: previous opening +- half_range on a grid, or the whole range after a loss
    local_half_range_m: float = 0.016
    grid_step_m: float = 0.002
    refine_steps_m: tuple[float, ...] = (0.001, 0.0005, 0.00025)
    tie_weight: float = 1e-3  # cost per metre away from the current opening: ties keep it
    truncation_m: float = 0.005  # a point's distance counts at most this much
    min_finger_points: int = 20  # fewer points below the hand: keep the opening

    def __post_init__(self):
        _require(self.grid_step_m > 0 and self.local_half_range_m >= 0,
                 f"opening.grid_step_m must be > 0 and opening.local_half_range_m >= 0, got "
                 f"{self.grid_step_m}, {self.local_half_range_m}")
        _require(0 <= self.start_m <= MAX_OPENING_M, f"opening.start_m must be in [0, {MAX_OPENING_M}], got {self.start_m}")


@dataclass(frozen=True)
class NeighbourSearch:
    """A hybrid radius / k-nearest neighbourhood (Open3D's ``KDTreeSearchParamHybrid``), its
    radius in voxels of the downsampled cloud."""

    radius_voxels: float
    max_nn: int

    def __post_init__(self):
        _require(self.radius_voxels > 0 and self.max_nn >= 1,
                 f"neighbourhood radius_voxels must be > 0 and max_nn >= 1, got {self.radius_voxels}, {self.max_nn}")

    def open3d(self, voxel_m: float):
        import open3d as o3d

        return o3d.geometry.KDTreeSearchParamHybrid(radius=self.radius_voxels * voxel_m, max_nn=self.max_nn)


# each with its own defaults, so that a flag can set one field (draccus decodes nested configs
# from the flags alone, not over the parent's default)
@dataclass(frozen=True)
class NormalsSearch(NeighbourSearch):
    """Where the downsampled cloud's normals are estimated."""

    radius_voxels: float = 2.0
    max_nn: int = 30


@dataclass(frozen=True)
class FeatureSearch(NeighbourSearch):
    """Where the FPFH features are computed."""

    radius_voxels: float = 5.0
    max_nn: int = 100


@dataclass
class GlobalRegistration:
    """FPFH + RANSAC (Open3D) when there is no usable previous pose, then a coarse ICP."""

    voxel_m: float = 0.005
    normals: NormalsSearch = field(default_factory=NormalsSearch)
    features: FeatureSearch = field(default_factory=FeatureSearch)
    ransac_n: int = 3
    max_correspondence_voxels: float = 1.5  # RANSAC inlier distance and distance checker
    edge_length_similarity: float = 0.9
    # RANSAC's iteration cap (it stops earlier at ransac_confidence). On noisy depth the
    # confidence is rarely reached, so the cap sets the cost: on the first frames of 16 lift
    # episodes x 3 openings, 100,000 / 30,000 / 10,000 / 3,000 iterations put 58 / 54 / 52 / 44
    # per cent of the structured_light tries in the right basin (clean: 88 / 85 / 85 / 75) at 1.46 /
    # 0.74 / 0.57 / 0.46 s of RANSAC a try (a loaded machine); the whole first-frame
    # re-initialisation of 8 such frames took 34.6 s at 100,000 and 9.8 s at 10,000, with
    # nothing accepted at a wrong pose either way
    ransac_iterations: int = 10000
    ransac_confidence: float = 0.999
    openings_tried: int = 9  # model openings tried, evenly over the range, until a good fit
    coarse_icp_correspondences_m: tuple[float, ...] = (0.03, 0.015)  # wide-basin rounds after RANSAC
    seed: int = 0

    def __post_init__(self):
        _require(self.voxel_m > 0, f"global_registration.voxel_m must be > 0, got {self.voxel_m}")
        _require(0 < self.ransac_confidence < 1, f"global_registration.ransac_confidence must be in (0, 1), "
                 f"got {self.ransac_confidence}")
        _require(self.openings_tried >= 1 and self.ransac_iterations >= 1 and self.ransac_n >= 3,
                 "global_registration.openings_tried and .ransac_iterations must be >= 1, .ransac_n >= 3")


@dataclass
class AxesAcquisition:
    """The first try of a re-initialisation, before FPFH + RANSAC: the observed cloud's centroid
    and principal axes put onto the model's, for each of the four sign choices that keep a
    rotation proper, best pre-score first, each followed by the wide-basin ICP rounds, a search
    of the opening over its whole range and the articulated ICP; the first fit that passes the
    quality gate is taken.

    Why: the gripper is elongated (finger spread, approach axis and depth have distinct extents),
    so its axes pin the rotation up to those signs. Forced re-initialisations on every 10th frame
    of a lift and a square iiwa episode (26 frames each, clean and structured_light depth):
    every one passed the gate, in the basin that RANSAC finds (position error median 0.04 /
    2.56 mm against RANSAC's 0.26 / 2.57), in 25 / 49 ms median (67 / 83 max) against RANSAC's
    300 / 520 ms (1.06 / 2.50 s max); a loaded machine, throwaway script. The two first frames'
    acquisitions were 30 per cent of the tracking time of 259 clean frames (150-frame clips).
    """

    enabled: bool = True
    openings_m: tuple[float, ...] = (0.0, 0.04, 0.08)  # model openings tried, in this order
    # the wide-basin rounds run on at most this many observed points (evenly strided): they only
    # need the basin; the articulated ICP after them uses all points
    coarse_points: int = 600
    # candidates are ordered by the mean distance of this many observed points to the model,
    # each distance truncated here (a 1-2 cm centroid offset of a one-sided view is expected)
    prescore_points: int = 300
    prescore_truncation_m: float = 0.01

    def __post_init__(self):
        _require(len(self.openings_m) >= 1 and all(0 <= o <= MAX_OPENING_M for o in self.openings_m),
                 f"axes.openings_m must be one or more openings in [0, {MAX_OPENING_M}], got {self.openings_m}")
        _require(self.coarse_points >= 7 and self.prescore_points >= 1 and self.prescore_truncation_m > 0,
                 "axes.coarse_points must be >= 7, axes.prescore_points >= 1, axes.prescore_truncation_m > 0")


@dataclass
class TrackerConfig:
    icp: IcpCriteria = field(default_factory=IcpCriteria)
    opening: OpeningSearch = field(default_factory=OpeningSearch)
    axes: AxesAcquisition = field(default_factory=AxesAcquisition)
    global_registration: GlobalRegistration = field(default_factory=GlobalRegistration)
    min_tool_points: int = 60  # fewer segmented points: the frame is lost
    # A fit is good when this fraction of the observed points lies within the correspondence
    # distance of the model, with this RMS: loose enough for noisy depth with flying pixels
    # (0.97 / 2 mm flagged a third of the frames there), tight enough that no wrong pose of
    # the tests or benchmarks passes.
    fitness_min: float = 0.9
    rmse_max_m: float = 0.003
    # nearest-sample look-up cells (see nearest_grid.py), reaching this far past the
    # correspondence distance
    grid_cell_m: float = 0.001
    grid_margin_m: float = 0.002

    def __post_init__(self):
        _require(0 < self.fitness_min <= 1, f"fitness_min must be in (0, 1], got {self.fitness_min}")
        _require(self.rmse_max_m > 0 and self.grid_cell_m > 0 and self.grid_margin_m >= 0,
                 "rmse_max_m and grid_cell_m must be > 0 and grid_margin_m >= 0")

    def to_record(self) -> dict:
        return asdict(self)

    @classmethod
    def from_record(cls, record: dict) -> TrackerConfig:
        """Inverse of :meth:`to_record`, for a record of any earlier form (flat records of datasets
        labelled before the nested configs: :func:`~lerobot_precise_labels.contract.upgrade_tracker_record`);
        the fields a record lacks (added since, e.g. the ICP stopping steps) take today's defaults."""
        d = upgrade_tracker_record(record)  # the contract's one upgrade path
        opening = dict(d.pop("opening"))
        opening["refine_steps_m"] = tuple(opening.get("refine_steps_m", OpeningSearch.refine_steps_m))
        glob = dict(d.pop("global_registration"))
        for part, kind in (("normals", NormalsSearch), ("features", FeatureSearch)):
            if part in glob:
                glob[part] = kind(**glob[part])
        if "coarse_icp_correspondences_m" in glob:
            glob["coarse_icp_correspondences_m"] = tuple(glob["coarse_icp_correspondences_m"])
        axes = dict(d.pop("axes", {}))
        if "openings_m" in axes:
            axes["openings_m"] = tuple(axes["openings_m"])
        return cls(icp=IcpCriteria(**d.pop("icp")), opening=OpeningSearch(**opening), axes=AxesAcquisition(**axes),
                   global_registration=GlobalRegistration(**glob), **d)


@dataclass
class FitResult:
    """One registration of the model to a frame's points (observed -> model)."""

    tool_from_world: np.ndarray  # 4x4
    opening_m: float
    fitness: float  # share of the observed points within the correspondence distance
    rmse_m: float  # RMS of those points' distances
    icp_iterations: int = 0  # Gauss-Newton iterations of the articulated ICP that made it

    def better_than(self, other: FitResult | None) -> bool:
        """More points explained, then the smaller RMS."""
        return other is None or (self.fitness, -self.rmse_m) > (other.fitness, -other.rmse_m)


@dataclass
class FrameEstimate:
    world_from_tool: np.ndarray | None  # 4x4
    opening_m: float
    fitness: float
    rmse_m: float
    num_points: int
    reinitialised: bool
    flagged: bool
    icp_iterations: int = 0  # of the articulated ICP whose fit was taken (FitResult.icp_iterations)


_GRIDS: dict = {}
_MODEL_AXES: dict = {}
# the four sign choices of the principal axes that keep a rotation proper (identity and the
# half turns about each axis)
_AXIS_SIGNS = (np.diag([1.0, 1.0, 1.0]), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
               np.diag([-1.0, -1.0, 1.0]))


def principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and principal axes (columns, largest extent first, right-handed) of a cloud."""
    centre = points.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((points - centre).T))
    axes = vectors[:, ::-1].copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return centre, axes


def _part_grids(model: GripperModel, margin_m: float, cell_m: float):
    """Look-up grids of hand, finger 1 and finger 2 (closed), and the same as the compiled
    loops' arrays (icp_kernels.part_arrays), built once per model."""
    key = (id(model), margin_m, cell_m)
    if key not in _GRIDS:
        grids = tuple(NearestSampleGrid(p, margin_m, cell_m) for p in
                      (model.hand_points, model.finger1_points_closed, model.finger2_points_closed))
        normals = (model.hand_normals, model.finger1_normals, model.finger2_normals)
        kernel = icp_kernels.part_arrays(grids, normals)
        _GRIDS[key] = (model, grids, kernel)
    return _GRIDS[key][1], _GRIDS[key][2]


_MODEL_FEATURES: dict = {}


def _fpfh(points: np.ndarray, g: GlobalRegistration):
    """Voxel-downsampled cloud with normals, and its FPFH features (Open3D)."""
    import open3d as o3d

    v = g.voxel_m
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).voxel_down_sample(v)
    pcd.estimate_normals(g.normals.open3d(v))
    feature = o3d.pipelines.registration.compute_fpfh_feature(pcd, g.features.open3d(v))
    return pcd, feature


@contextmanager
def _open3d_single_thread():
    import open3d as o3d

    previous = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(previous)


def small_motion(step: np.ndarray) -> np.ndarray:
    """4x4 rigid motion from a (rotation vector, translation) Gauss-Newton step."""
    return icp_kernels.small_motion(np.ascontiguousarray(step[:6], dtype=np.float64))


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


class GripperTracker:
    def __init__(self, model: GripperModel, config: TrackerConfig | None = None):
        self.model = model
        self.cfg = config or TrackerConfig()
        self._grids, self._kernel_parts = _part_grids(model, self.cfg.icp.max_correspondence_m + self.cfg.grid_margin_m,
                                                      self.cfg.grid_cell_m)
        self._axis = np.ascontiguousarray(model.finger1_axis, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        self._prev: np.ndarray | None = None  # world_from_tool of the last good frame
        self._opening = self.cfg.opening.start_m

    # -- pieces ----------------------------------------------------------------------------
    def _icp_open3d(self, points_world: np.ndarray, tool_from_world_init: np.ndarray, opening_m: float,
                    max_correspondence_m: float) -> np.ndarray:
        """Open3D point-to-plane ICP: the wide-basin rounds after a global registration."""
        import open3d as o3d

        reg = o3d.pipelines.registration
        model_pts, model_nrm = self.model.points(opening_m)
        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model_pts))
        target.normals = o3d.utility.Vector3dVector(model_nrm)
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_world))
        result = reg.registration_icp(
            source, target, max_correspondence_m, tool_from_world_init,
            reg.TransformationEstimationPointToPlane(),
            reg.ICPConvergenceCriteria(max_iteration=self.cfg.icp.max_iterations),
        )
        return np.asarray(result.transformation)

    def _nearest(self, points_tool: np.ndarray, opening_m: float):
        """Nearest model sample (point, normal, distance, opening sign) over hand and both fingers
        at an opening (icp_kernels.py)."""
        return icp_kernels.nearest_parts(np.ascontiguousarray(points_tool, dtype=np.float64),
                                         0.5 * opening_m * self._axis, self._kernel_parts)

    def _icp(self, points_world: np.ndarray, tool_from_world_init: np.ndarray, opening_m: float) -> FitResult:
        """Articulated point-to-plane ICP (scene -> model): pose and opening, Gauss-Newton steps.

        Seven unknowns: a small rotation, a translation and the opening (the fingers slide by
        +-opening/2 along the tool x axis, so a finger sample's residual changes by
        -+(n . axis)/2 per metre of opening). Fitting the opening with the pose removes the
        alternation of separate opening searches and rigid ICP rounds. Correspondences are
        looked up (nearest_grid.py). Quality measures are Open3D's: fitness = share of points
        with a model sample within the correspondence distance, RMSE of those distances.
        """
        cfg = self.cfg.icp
        stride = max(1, int(np.ceil(len(points_world) / cfg.max_points)))
        pts = np.ascontiguousarray(points_world[::stride], dtype=np.float64)
        # Huber weights: flying pixels at the fingers' edges pull less than surface points
        T, opening, iterations = icp_kernels.articulated_icp(
            pts, np.ascontiguousarray(tool_from_world_init, dtype=np.float64), float(opening_m), self._axis,
            self._kernel_parts, cfg.kernel_criteria(MAX_OPENING_M))
        opening = float(opening)
        x = points_world @ T[:3, :3].T + T[:3, 3]
        d = self._nearest(x, opening)[2]
        ok = d <= cfg.max_correspondence_m
        fitness = float(ok.mean()) if len(d) else 0.0
        rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("inf")
        return FitResult(T, opening, fitness, rmse, int(iterations))

    def _opening_cost(self, finger_pts: np.ndarray, opening_m: float) -> float:
        """Mean truncated distance of finger-region points to the nearer finger at an opening."""
        return icp_kernels.opening_cost(finger_pts, 0.5 * opening_m * self._axis, self._kernel_parts,
                                        self.cfg.opening.truncation_m)

    def _fit_opening(self, points_tool: np.ndarray, opening_m: float, full_range: bool = False) -> float:
        """The opening that best explains the points below the hand (a 1-D search, then refined).

        Nearest-neighbour updates alone have a narrow basin (points on a finger's inner face
        match its outer face when the guess is 20 mm off), so candidates on a grid are scored
        first: around the previous opening, or over the whole range after a loss.
        """
        search = self.cfg.opening
        finger_pts = np.ascontiguousarray(points_tool[points_tool[:, 2] > self.model.finger_region_min_z])
        if len(finger_pts) < search.min_finger_points:
            return opening_m  # too little of the fingers seen: keep the opening
        step = search.grid_step_m
        if full_range:
            grid = np.arange(0.0, MAX_OPENING_M + 1e-9, step)
        else:
            half = search.local_half_range_m
            grid = np.clip(opening_m + np.arange(-half, half + 1e-4, step), 0.0, MAX_OPENING_M)
        # ties (e.g. every candidate truncated) keep the opening closest to the current one
        costs = np.array([self._opening_cost(finger_pts, w) for w in grid]) + search.tie_weight * np.abs(grid - opening_m)
        w = float(grid[int(np.argmin(costs))])
        for refine in search.refine_steps_m:  # local refinement around the best candidate
            candidates = np.clip([w - refine, w, w + refine], 0.0, MAX_OPENING_M)
            w = float(candidates[int(np.argmin([self._opening_cost(finger_pts, c) for c in candidates]))])
        return w

    def global_registration(self, points_world: np.ndarray, opening_m: float, observed_features=None) -> np.ndarray:
        """tool_from_world from FPFH + RANSAC (observed -> model) at one model opening.
        ``observed_features``: ``_fpfh(points_world, ...)`` when the caller has it already (a
        re-initialisation tries several openings on the same points)."""
        import open3d as o3d

        reg = o3d.pipelines.registration
        g = self.cfg.global_registration
        # RANSAC's "too few correspondences after mutual filter" warning goes to stdout, into
        # the JSON a command or benchmark prints; the fallback it announces is what we want
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        o3d.utility.random.seed(g.seed)
        src, src_f = _fpfh(points_world, g) if observed_features is None else observed_features
        # the model's side depends only on the opening: computed once per process (a third of
        # a re-initialisation's FPFH time), the same objects Open3D would compute again
        key = (id(self.model), float(opening_m), g.voxel_m, g.normals, g.features)
        if key not in _MODEL_FEATURES:
            _MODEL_FEATURES[key] = (self.model, *_fpfh(self.model.points(opening_m)[0], g))
        _, tgt, tgt_f = _MODEL_FEATURES[key]
        max_corr = g.max_correspondence_voxels * g.voxel_m
        result = reg.registration_ransac_based_on_feature_matching(
            src, tgt, src_f, tgt_f, True, max_corr, reg.TransformationEstimationPointToPoint(False), g.ransac_n,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(g.edge_length_similarity),
             reg.CorrespondenceCheckerBasedOnDistance(max_corr)],
            reg.RANSACConvergenceCriteria(g.ransac_iterations, g.ransac_confidence),
        )
        return np.asarray(result.transformation)

    def resolve_symmetry(self, world_from_tool: np.ndarray) -> np.ndarray:
        """The pose or its half turn about the approach axis: the one nearer the previous pose,
        or on a first frame the one whose x axis points to world +y or sideways."""
        flipped = world_from_tool.copy()
        flipped[:3, :3] = world_from_tool[:3, :3] @ _HALF_TURN_Z
        if self._prev is not None:
            def angle(T):
                c = (np.trace(self._prev[:3, :3].T @ T[:3, :3]) - 1) / 2
                return np.arccos(np.clip(c, -1, 1))
            return world_from_tool if angle(world_from_tool) <= angle(flipped) else flipped
        return world_from_tool if world_from_tool[1, 0] >= 0 else flipped

    def _good(self, fit: FitResult) -> bool:
        return fit.fitness >= self.cfg.fitness_min and fit.rmse_m <= self.cfg.rmse_max_m

    def _reinitialise(self, points_world):
        """Global registration, then a coarse-to-fine ICP over a grid of openings.

        Open3D runs single-threaded here: its multi-threaded RANSAC and ICP reductions are not
        reproducible run to run, and labels must be identical however the work is sharded.
        """
        with _open3d_single_thread():
            return self._reinitialise_search(points_world)

    def axes_acquisition(self, points_world: np.ndarray) -> FitResult | None:
        """The cheap re-initialisation (:class:`AxesAcquisition`): the best fit found, good or
        not (``None`` when disabled)."""
        a = self.cfg.axes
        if not a.enabled:
            return None
        centre, axes = principal_axes(points_world)
        coarse = points_world[::max(1, int(np.ceil(len(points_world) / a.coarse_points)))]
        probe = points_world[::max(1, int(np.ceil(len(points_world) / a.prescore_points)))]
        best = None
        for opening in a.openings_m:
            key = (id(self.model), float(opening))
            if key not in _MODEL_AXES:
                _MODEL_AXES[key] = (self.model, *principal_axes(self.model.points(opening)[0]))
            _, model_centre, model_axes = _MODEL_AXES[key]
            candidates = []
            for signs in _AXIS_SIGNS:
                rotation = model_axes @ signs @ axes.T  # tool_from_world: observed axes onto the model's
                tool_from_world = np.eye(4)
                tool_from_world[:3, :3] = rotation
                tool_from_world[:3, 3] = model_centre - rotation @ centre
                distance = self._nearest(probe @ rotation.T + tool_from_world[:3, 3], opening)[2]
                candidates.append((float(np.mean(np.minimum(distance, a.prescore_truncation_m))), tool_from_world))
            for _, tool_from_world in sorted(candidates, key=lambda c: c[0]):
                for corr in self.cfg.global_registration.coarse_icp_correspondences_m:
                    tool_from_world = self._icp_open3d(coarse, tool_from_world, opening, corr)
                candidate = self._refine(points_world, tool_from_world, opening, full_range=True)
                if candidate.better_than(best):
                    best = candidate
                if self._good(best):
                    return best
        return best

    def _reinitialise_search(self, points_world) -> FitResult:
        g = self.cfg.global_registration
        best = self.axes_acquisition(points_world)
        if best is not None and self._good(best):
            return best
        # the observed side's features are the same for every opening: computed once, not per
        # opening (0.16-0.35 s each on a lift frame's ~3,500 points, throwaway profile)
        observed = _fpfh(points_world, g)
        for opening in np.linspace(0.0, MAX_OPENING_M, g.openings_tried):
            tool_from_world = self.global_registration(points_world, opening, observed)
            for corr in g.coarse_icp_correspondences_m:
                tool_from_world = self._icp_open3d(points_world, tool_from_world, opening, corr)
            candidate = self._refine(points_world, tool_from_world, opening, full_range=True)
            if candidate.better_than(best):
                best = candidate
            if self._good(best):
                break
        return best

    def _refine(self, points_world, tool_from_world, opening, full_range: bool = False) -> FitResult:
        """Opening searched at the current pose (wide basin; ``full_range``: over every opening,
        not around ``opening``), then pose and opening together."""
        pts_tool = points_world @ tool_from_world[:3, :3].T + tool_from_world[:3, 3]
        opening = self._fit_opening(pts_tool, opening, full_range)
        return self._icp(points_world, tool_from_world, opening)

    # -- per frame ---------------------------------------------------------------------------
    def update(self, points_world: np.ndarray, force_reinit: bool = False) -> FrameEstimate:
        n = len(points_world)
        if n < self.cfg.min_tool_points:
            self._prev = None  # lost: the next frame re-initialises
            return FrameEstimate(None, self._opening, 0.0, float("inf"), n, False, True)
        reinit = force_reinit or self._prev is None
        result = None
        if not reinit:
            result = self._refine(points_world, invert(self._prev), self._opening)
            if not self._good(result):
                reinit = True
        if reinit:
            candidate = self._reinitialise(points_world)
            if result is None or candidate.fitness > result.fitness:
                result = candidate
        world_from_tool = self.resolve_symmetry(invert(result.tool_from_world))
        good = self._good(result)
        self._prev = world_from_tool if good else None
        self._opening = result.opening_m
        return FrameEstimate(world_from_tool, result.opening_m, result.fitness, result.rmse_m, n, reinit, not good,
                             result.icp_iterations)
