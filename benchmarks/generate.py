"""Simulation speed on this machine, as JSON: control steps per second (physics + controller,
the cost of `generate`) and RGB-D renders per second per camera (the cost of re-rendering a
demonstration for conversion), each as the median of repeated timed blocks.

    uv run python benchmarks/generate.py [--task=lift] [--robot=iiwa] [--repeats=5]

The baseline in the same run is a bare MuJoCo `mj_step` loop on the same compiled model, so
`control_step_vs_bare_physics` says what robosuite's controller and bookkeeping add.
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass

import numpy as np
from flags import parse


def _median_rate(fn, count: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(count):
            fn()
        rates.append(count / (time.perf_counter() - t0))
    return statistics.median(rates)


@dataclass
class GenerateBenchConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    task: str = "lift"  # a registered task
    robot: str = "iiwa"  # iiwa or panda
    repeats: int = 5  # timed repeats (the median is reported)
    steps: int = 100  # control steps per timed repeat
    renders: int = 10  # renders per timed repeat


def main() -> None:
    import mujoco

    from lerobot_precise_labels.sim.cameras import render_rgbd
    from lerobot_precise_labels.sim.factory import make_env
    from lerobot_precise_labels.sim.ground_truth import tool_state

    a = parse(GenerateBenchConfig)

    env = make_env(a.task, a.robot, render=True)
    env.reset()
    hold = np.concatenate([tool_state(env.sim).pos_m, [np.pi, 0.0, 0.0], [-1.0]])
    step_hz = _median_rate(lambda: env.step(hold), a.steps, a.repeats)
    substeps = int(round(1.0 / (env.control_freq * env.model_timestep)))
    model, data = env.sim.model._model, env.sim.data._data
    bare_hz = _median_rate(lambda: [mujoco.mj_step(model, data) for _ in range(substeps)], a.steps, a.repeats)

    rig = env.rig
    renders = {}
    for cam in rig.reconstruction_camera_names:
        renders[cam] = _median_rate(
            lambda c=cam: render_rgbd(env.sim, c, rig.reconstruction_height_px, rig.reconstruction_width_px),
            a.renders, a.repeats,
        )
    for cam in rig.policy_cameras:
        renders[cam] = _median_rate(
            lambda c=cam: render_rgbd(env.sim, c, rig.policy_height_px, rig.policy_width_px), a.renders, a.repeats
        )
    env.close()
    print(json.dumps({
        "benchmark": "generate",
        "task": a.task, "robot": a.robot, "repeats": a.repeats,
        "control_steps_per_s": round(step_hz, 1),
        "bare_physics_control_steps_per_s": round(bare_hz, 1),
        "control_step_vs_bare_physics": round(bare_hz / step_hz, 2),
        "rgbd_renders_per_s": {k: round(v, 1) for k, v in renders.items()},
        "reconstruction_resolution_px": [rig.reconstruction_height_px, rig.reconstruction_width_px],
        "policy_resolution_px": [rig.policy_height_px, rig.policy_width_px],
    }, indent=1))


if __name__ == "__main__":
    main()
