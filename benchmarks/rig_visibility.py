"""How well the rig sees the painted tool over whole scripted episodes, as JSON.

    uv run python benchmarks/rig_visibility.py [--tasks=lift,stack,square] [--robots=iiwa,panda] [--stride=2]

For attempt 0 of each (task, robot), every `stride`-th frame is re-rendered (segmentation
render = truth) from every reconstruction camera. Reported per camera: min / median tool
pixels; per episode: the minimum over frames of the total tool pixels and of the number of
cameras that see at least `min_pixels` tool pixels (the labeller wants several sides).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from flags import parse


def measure(task: str, robot: str, stride: int, min_pixels: int) -> dict:
    from lerobot_precise_labels.sim.cameras import render_geom_segmentation
    from lerobot_precise_labels.sim.episode import run_attempt
    from lerobot_precise_labels.sim.factory import make_env
    from lerobot_precise_labels.sim.ground_truth import gripper_geom_ids

    physics_env = make_env(task, robot, render=False)
    record = run_attempt(physics_env, task, 0, 0)
    physics_env.close()
    env = make_env(task, robot, render=True)
    env.reset()
    ids = np.array(sorted(gripper_geom_ids(env.sim)))
    rig = env.rig
    counts = []  # (frames, cameras)
    for state in record.states[::stride]:
        env.sim.set_state_from_flattened(state)
        env.sim.forward()
        counts.append([
            int(np.isin(render_geom_segmentation(env.sim, cam, rig.reconstruction_height_px, rig.reconstruction_width_px),
                        ids).sum())
            for cam in rig.reconstruction_camera_names
        ])
    env.close()
    c = np.asarray(counts)
    return {
        "task": task, "robot": robot, "frames_checked": len(c), "success": record.success,
        "per_camera": {cam: {"min_px": int(c[:, i].min()), "median_px": float(np.median(c[:, i]))}
                       for i, cam in enumerate(rig.reconstruction_camera_names)},
        "min_total_tool_px": int(c.sum(1).min()),
        "median_total_tool_px": float(np.median(c.sum(1))),
        "min_cameras_seeing_tool": int((c >= min_pixels).sum(1).min()),
        "median_cameras_seeing_tool": float(np.median((c >= min_pixels).sum(1))),
    }


@dataclass
class RigVisibilityConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    tasks: str = "lift,stack,square"  # comma-separated
    robots: str = "iiwa,panda"  # comma-separated
    stride: int = 2  # every this many frames is checked
    min_pixels: int = 100  # tool pixels a camera must see to count as seeing it


def main() -> None:
    a = parse(RigVisibilityConfig)
    rows = [measure(t, r, a.stride, a.min_pixels) for t in a.tasks.split(",") for r in a.robots.split(",")]
    print(json.dumps({"benchmark": "rig_visibility", "min_pixels": a.min_pixels, "results": rows,
                      "min_cameras_seeing_tool": min(r["min_cameras_seeing_tool"] for r in rows)}, indent=1))


if __name__ == "__main__":
    main()
