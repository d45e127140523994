"""Success rate of the scripted demonstrators: N seeded attempts per (task, robot), as JSON.

    uv run python benchmarks/demo_success.py --attempts=20 [--tasks=lift,stack,square]

Attempt k of a pair uses the same seeds as attempt k of `generate --seed=SEED`, so these rates
are the rates `generate` sees. One process per pair, at most two at a time (2 cores).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from dataclasses import dataclass

from flags import parse


def _rate(job):
    task, robot, attempts, seed = job
    from lerobot_precise_labels.sim.episode import run_attempt
    from lerobot_precise_labels.sim.factory import make_env

    env = make_env(task, robot, render=False)
    t0 = time.perf_counter()
    outcomes = [run_attempt(env, task, seed, k) for k in range(attempts)]
    wall_s = time.perf_counter() - t0
    env.close()
    ok = [o.success for o in outcomes]
    return {
        "task": task, "robot": robot, "attempts": attempts, "successes": int(sum(ok)),
        "success_rate": sum(ok) / attempts, "failed_attempt_indices": [k for k, s in enumerate(ok) if not s],
        "median_episode_steps": sorted(o.num_samples for o in outcomes)[attempts // 2], "wall_s": round(wall_s, 1),
    }


@dataclass
class DemoSuccessConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    attempts: int = 20  # seeded attempts per (task, robot)
    seed: int = 0  # attempt k uses the seeds of `generate --seed=SEED`'s attempt k
    tasks: str = "lift,stack,square"  # comma-separated
    robots: str = "iiwa,panda"  # comma-separated
    processes: int = 2  # pairs run at a time


def main() -> None:
    a = parse(DemoSuccessConfig)
    jobs = [(t, r, a.attempts, a.seed) for t in a.tasks.split(",") for r in a.robots.split(",")]
    with mp.get_context("spawn").Pool(a.processes) as pool:
        rows = pool.map(_rate, jobs)
    print(json.dumps({"benchmark": "demo_success", "seed": a.seed, "results": rows,
                      "min_success_rate": min(r["success_rate"] for r in rows)}, indent=1))


if __name__ == "__main__":
    main()
