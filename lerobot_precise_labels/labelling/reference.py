"""The reference pipeline as the paper states it, kept as the baseline that benchmarks beat.

Largest colour cluster; on the first frame FPFH + RANSAC then ICP; on every other frame plain
point-to-point ICP from the previous pose; a rigid model at one fixed opening; the *model* is
registered onto the observed cloud. No opening estimate (the fixed opening is reported), no
re-initialisation, no flags.
"""

from __future__ import annotations

import numpy as np

from lerobot_precise_labels.labelling.gripper_model import GripperModel
from lerobot_precise_labels.labelling.tracker import FrameEstimate, GripperTracker, TrackerConfig, invert


class ReferenceTracker:
    def __init__(self, model: GripperModel, fixed_opening_m: float = 0.04, max_correspondence_m: float = 0.008,
                 max_iterations: int = 30, min_points: int = 10):
        self.model = model
        self.opening = fixed_opening_m
        self.max_corr = max_correspondence_m
        self.max_iterations = max_iterations
        self.min_points = min_points  # fewer segmented points: no estimate
        # the project's tracker lends its global registration and symmetry convention
        self._helper = GripperTracker(model, TrackerConfig())
        self.reset()

    def reset(self) -> None:
        self._prev: np.ndarray | None = None  # world_from_tool

    def update(self, points_world: np.ndarray) -> FrameEstimate:
        import open3d as o3d

        reg = o3d.pipelines.registration
        if len(points_world) < self.min_points:
            return FrameEstimate(self._prev, self.opening, 0.0, float("inf"), len(points_world), False, False)
        first = self._prev is None
        if first:  # global registration gives tool_from_world (observed -> model): invert for model -> scene
            init = invert(self._helper.global_registration(points_world, self.opening))
        else:
            init = self._prev
        model_pts, _ = self.model.points(self.opening)
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model_pts))  # model -> scene
        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_world))
        result = reg.registration_icp(source, target, self.max_corr, init, reg.TransformationEstimationPointToPoint(),
                                      reg.ICPConvergenceCriteria(max_iteration=self.max_iterations))
        world_from_tool = np.asarray(result.transformation)
        if first:
            world_from_tool = self._helper.resolve_symmetry(world_from_tool)
        self._prev = world_from_tool
        return FrameEstimate(world_from_tool, self.opening, float(result.fitness), float(result.inlier_rmse),
                             len(points_world), first, False)
