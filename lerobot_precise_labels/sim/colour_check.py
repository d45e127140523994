"""Is the tool's colour unique in the scene? Checked against the simulator's segmentation.

Segmenting the tool by colour only works if nothing else in view has that colour. This check
renders every rig camera, takes the geom-id segmentation render as truth, and counts the
non-gripper pixels whose colour falls in the tool's colour range. Pixels on the gripper's
silhouette (within ``edge_band_px`` of a gripper pixel) are not counted: multisampled
rendering blends the tool's colour into its neighbours there, which is a property of the
tool's own outline, not a clash with another object.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from lerobot_precise_labels.tool_colour import HsvColourRange


@dataclass
class ColourCheckConfig:
    """`lerobot-precise-labels check-colour`: is the tool colour unique in these scenes?"""

    tasks: list[str] | None = None  # None: every registered task
    robots: list[str] = field(default_factory=lambda: ["iiwa", "panda"])
    tool_rgba: list[float] = field(default_factory=lambda: [1.0, 0.0, 1.0, 1.0])
    hue_tolerance_deg: float = 20.0
    seeds: list[int] = field(default_factory=lambda: [0, 1])  # scene resets checked per pair


def run_colour_check(cfg: ColourCheckConfig) -> dict:
    """Check every (task, robot, seed); returns per-scene results, clashes listed, never raises."""
    from lerobot_precise_labels.sim.episode import reseed_scene
    from lerobot_precise_labels.sim.factory import make_env
    from lerobot_precise_labels.sim.tasks import available_tasks

    colour_range = HsvColourRange.around_rgba(cfg.tool_rgba, hue_tolerance_deg=cfg.hue_tolerance_deg)
    results = []
    for task in cfg.tasks if cfg.tasks is not None else available_tasks():
        for robot in cfg.robots:
            env = make_env(task, robot, tool_rgba=cfg.tool_rgba)
            for seed in cfg.seeds:
                reseed_scene(env, seed)
                env.reset()
                reports = colour_report(env, colour_range)
                results.append({
                    "task": task, "robot": robot, "seed": seed,
                    "clashing_pixels": sum(r.clashing_pixels for r in reports),
                    "clashes": {r.camera: r.clashing_geoms for r in reports if r.clashing_pixels},
                    "tool_pixels": {r.camera: r.tool_pixels for r in reports},
                })
            env.close()
    return {"tool_rgba": list(cfg.tool_rgba), "unique": all(r["clashing_pixels"] == 0 for r in results),
            "results": results}


class ToolColourClash(AssertionError):
    """Raised when scene pixels other than the gripper's fall in the tool's colour range."""


@dataclass
class CameraColourReport:
    camera: str
    tool_pixels: int
    tool_pixels_in_range: int
    clashing_pixels: int
    clashing_geoms: dict[str, int] = field(default_factory=dict)


def colour_report(env, colour_range: HsvColourRange, cameras: list[str] | None = None,
                  height_px: int | None = None, width_px: int | None = None,
                  edge_band_px: int = 1) -> list[CameraColourReport]:
    """Per-camera counts at the env's current state."""
    sim = env.sim
    rig = env.rig
    cameras = cameras or [*rig.reconstruction_camera_names, *rig.policy_cameras]
    from scipy.ndimage import binary_dilation

    from lerobot_precise_labels.sim.cameras import render_geom_segmentation, render_rgb
    from lerobot_precise_labels.sim.ground_truth import gripper_geom_ids

    tool_ids = np.array(sorted(gripper_geom_ids(sim)))
    reports = []
    for cam in cameras:
        if cam in rig.reconstruction_camera_names:
            h, w = height_px or rig.reconstruction_height_px, width_px or rig.reconstruction_width_px
        else:
            h, w = height_px or rig.policy_height_px, width_px or rig.policy_width_px
        rgb = render_rgb(sim, cam, h, w)
        seg = render_geom_segmentation(sim, cam, h, w)
        tool = np.isin(seg, tool_ids)
        in_range = colour_range.contains(rgb)
        near_tool = binary_dilation(tool, structure=np.ones((3, 3), bool), iterations=edge_band_px) if edge_band_px else tool
        clash = in_range & ~near_tool
        owners = Counter(
            (sim.model.geom_id2name(int(g)) or f"geom#{int(g)}") if g >= 0 else "background"
            for g in seg[clash]
        )
        reports.append(
            CameraColourReport(
                camera=cam,
                tool_pixels=int(tool.sum()),
                tool_pixels_in_range=int((tool & in_range).sum()),
                clashing_pixels=int(clash.sum()),
                clashing_geoms=dict(owners.most_common(5)),
            )
        )
    return reports


def check_tool_colour_unique(env, colour_range: HsvColourRange | None = None, **kwargs) -> list[CameraColourReport]:
    """Raise :class:`ToolColourClash` naming cameras and geoms if any scene pixel clashes."""
    colour_range = colour_range or HsvColourRange.around_rgba(env.tool_rgba)
    reports = colour_report(env, colour_range, **kwargs)
    bad = [r for r in reports if r.clashing_pixels > 0]
    if bad:
        lines = [
            f"  camera {r.camera}: {r.clashing_pixels} non-gripper pixels in the tool's colour range "
            f"(hue {colour_range.hue_centre_deg:.0f}+-{colour_range.hue_tolerance_deg:.0f} deg); "
            f"owners: {r.clashing_geoms}"
            for r in bad
        ]
        raise ToolColourClash(
            f"tool colour rgba={tuple(env.tool_rgba)} is not unique in {type(env).__name__}:\n" + "\n".join(lines)
        )
    return reports
