"""Does check-robot tell which demonstrations the Panda can follow? Margins, planted faults, replays.

    uv run python benchmarks/robot_check.py [--tasks=lift,stack,...] [--episodes=10] [--replay=true]

Per task, ``--episodes`` Panda (TD) and iiwa (HD) demonstrations are generated from the same
scene seeds (cached in ``--workdir``), and the Panda's inverse kinematics is solved for every
frame's true tool pose (``sim/robot_check.py``, the ``check-robot`` command's core):

- TD: the Panda's own demonstrations must all be feasible (a verdict against one is a false alarm);
- HD: which of the iiwa's demonstrations the Panda can follow, and why not;
- planted faults on the first TD demonstration, from frame ``--start``: the scene shifted 0.6 m
  out of reach (caught where it starts), the wrist turned a whole turn about the approach axis,
  smoothly over 6 s (caught where a joint reaches its limit), the rest replayed at 3x speed
  (caught where it starts);
- with ``--replay=true``: every HD demonstration's own commanded setpoints (perfect labels) played
  open loop on the Panda from the same scene (benchmarks/executability.py's rollout), against
  the verdict: a confusion table. A replay that fails for a reason that is not kinematic (the
  object sits differently in the Panda's hand) is a failure the verdict cannot see.

Prints JSON: per task the counts, the worst margins, the planted faults' first frames, the
confusion table, and the solver's frames/s (median over the demonstrations; per wall second and
per second of the process's CPU, which is one core's speed on a shared machine).
"""

from __future__ import annotations

import json
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flags import parse

from lerobot_precise_labels.sim.task_facts import all_task_facts

WRIST_TURN_FRAMES = 120


@dataclass
class RobotCheckBenchConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    tasks: str = ",".join(all_task_facts())  # comma-separated
    episodes: int = 10  # TD and HD demonstrations per task
    seed: int = 300  # generate seed: not the seeds of the policy benchmarks' demonstrations
    start: int = 40  # where each planted fault begins
    replay: bool = True  # replay HD's commanded setpoints on the Panda for the confusion table
    workdir: Path = Path("runs/robot_check")


def _planted(state: np.ndarray, start: int) -> dict[str, np.ndarray]:
    from scipy.spatial.transform import Rotation

    from lerobot_precise_labels.geometry import matrix_from_rot6d, rot6d_from_matrix

    far = state.copy()
    far[start:, 0] += 0.6
    # a smooth whole turn about the approach axis over 6 s (slow enough for the joints' speed and
    # acceleration limits, so the joint limit is what stops it); the episode is held at its last
    # pose for as long, so the turn has the frames to reach the limit
    turned = np.concatenate([state, np.repeat(state[-1:], WRIST_TURN_FRAMES, axis=0)])
    rot = matrix_from_rot6d(turned[:, 3:9])
    for t in range(start, len(turned)):
        angle = np.pi * (1 - np.cos(np.pi * min(1.0, (t - start) / WRIST_TURN_FRAMES)))
        turned[t, 3:9] = rot6d_from_matrix(rot[t] @ Rotation.from_rotvec([0, 0, angle]).as_matrix())
    return {"out_of_reach": far, "wrist_turn": turned, "speed_3x": np.concatenate([state[:start], state[start::3]])}


def run_task(task: str, a: RobotCheckBenchConfig) -> dict:
    from executability import read_demos, rollout

    from lerobot_precise_labels.sim.generate import GenerateConfig, generate
    from lerobot_precise_labels.sim.robot_check import RobotCheckConfig, RobotModel, check_trajectory, verdict
    from lerobot_precise_labels.sim.tasks import get_task

    d = a.workdir / task
    d.mkdir(parents=True, exist_ok=True)
    files = {"td": d / "td_panda.hdf5", "hd": d / "hd_iiwa.hdf5"}
    for role, robot in (("td", "panda"), ("hd", "iiwa")):
        if not files[role].exists():
            generate(GenerateConfig(task=task, robot=robot, episodes=a.episodes, seed=a.seed, output=files[role],
                                    workers=2, resume=files[role].with_name(files[role].name + ".partial").exists()),
                     show_progress=False)
    cfg, model = RobotCheckConfig(), RobotModel(task, "panda")
    out: dict = {"task": task, "episodes": a.episodes}
    rates, cpu_rates = [], []  # frames per wall second, and per second of this process's CPU (one core)
    for role in ("td", "hd"):
        rows = []
        for demo in read_demos(files[role]):
            t0, c0 = time.perf_counter(), time.process_time()
            margins = check_trajectory(model, demo["state"], 20.0, cfg)
            rates.append(len(demo["state"]) / (time.perf_counter() - t0))
            cpu_rates.append(len(demo["state"]) / max(time.process_time() - c0, 1e-9))
            v = verdict(margins, cfg)
            rows.append({"demo": demo["name"], "scene_seed": demo["scene_seed"], "feasible": v.feasible,
                         "first_infeasible_frame": v.first_infeasible_frame, "why": v.why, "worst": v.worst})
        out[role] = {"feasible": sum(r["feasible"] for r in rows), "of": len(rows), "demos": rows}
    out["td_false_alarms"] = out["td"]["of"] - out["td"]["feasible"]
    first = read_demos(files["td"])[0]["state"]
    out["planted"] = {}
    for name, state in _planted(first, a.start).items():
        v = verdict(check_trajectory(model, state, 20.0, cfg), cfg)
        out["planted"][name] = {"caught": not v.feasible, "first_infeasible_frame": v.first_infeasible_frame,
                                "planted_at": a.start, "why": v.why}
    out["frames_per_s_median"] = round(statistics.median(rates), 1)
    out["frames_per_cpu_s_median"] = round(statistics.median(cpu_rates), 1)
    if a.replay:
        horizon = get_task(task).horizon_steps
        table = {"feasible_success": 0, "feasible_failure": 0, "infeasible_success": 0, "infeasible_failure": 0}
        cache = d / f"replays_{a.episodes}_{a.seed}.json"  # the replays do not depend on the check's bounds
        replays = json.loads(cache.read_text()) if cache.exists() else {}
        for demo, row in zip(read_demos(files["hd"]), out["hd"]["demos"], strict=True):
            if demo["name"] not in replays:
                replays[demo["name"]] = bool(rollout({
                    "key": demo["name"], "task": task, "scene_seed": demo["scene_seed"], "mode": "open",
                    "actions": demo["commanded"], "demo_state": demo["state"], "horizon": horizon, "chunk": 8})["success"])
                cache.write_text(json.dumps(replays))
            row["replay_success"] = replays[demo["name"]]
            key = ("feasible" if row["feasible"] else "infeasible") + ("_success" if row["replay_success"] else "_failure")
            table[key] += 1
        out["confusion_hd_commanded_open_loop"] = table
    return out


def main() -> None:
    a = parse(RobotCheckBenchConfig)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    tasks = [t.strip() for t in a.tasks.split(",") if t.strip()]
    unknown = [t for t in tasks if t not in all_task_facts()]
    if unknown:
        raise SystemExit(f"--tasks: unknown {unknown}; known: {', '.join(all_task_facts())}")
    results = []
    for task in tasks:
        cache = a.workdir / task / f"result_{a.episodes}_{a.seed}_{a.start}_{int(a.replay)}.json"
        if cache.exists():
            results.append(json.loads(cache.read_text()))
            continue
        result = run_task(task, a)
        cache.write_text(json.dumps(result))
        results.append(result)
    summary = {"td_false_alarms": sum(r["td_false_alarms"] for r in results),
               "td_demos": sum(r["td"]["of"] for r in results),
               "planted_caught": sum(p["caught"] for r in results for p in r["planted"].values()),
               "planted": sum(len(r["planted"]) for r in results),
               "frames_per_s_median": statistics.median(r["frames_per_s_median"] for r in results),
               "frames_per_cpu_s_median": statistics.median(r.get("frames_per_cpu_s_median", float("nan"))
                                                            for r in results)}
    print(json.dumps({"benchmark": "robot_check", "summary": summary, "tasks": results}))


if __name__ == "__main__":
    main()
