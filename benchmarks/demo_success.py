"""Success rate of the scripted demonstrators: N seeded attempts per (task, robot), as JSON.

    uv run python benchmarks/demo_success.py --attempts=20 [--tasks=lift,stack,square]

Attempt k of a pair uses the same seeds as attempt k of `generate --seed=SEED`, so these rates
are the rates `generate` sees. One process per pair, at most two at a time (2 cores).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time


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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--attempts", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tasks", default="lift,stack,square")
    p.add_argument("--robots", default="iiwa,panda")
    p.add_argument("--processes", type=int, default=2)
    a = p.parse_args()
    jobs = [(t, r, a.attempts, a.seed) for t in a.tasks.split(",") for r in a.robots.split(",")]
    with mp.get_context("spawn").Pool(a.processes) as pool:
        rows = pool.map(_rate, jobs)
    print(json.dumps({"benchmark": "demo_success", "seed": a.seed, "results": rows,
                      "min_success_rate": min(r["success_rate"] for r in rows)}, indent=1))


if __name__ == "__main__":
    main()
