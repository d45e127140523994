"""Can the Panda execute the labels? No policy: demonstrations replayed on the Panda, as JSON.

    uv run python benchmarks/executability.py [--tasks=lift,stack,...] [--episodes=5] [--workdir=DIR]
        [--rows=td_setpoints,hd_commanded,hd/]

For each task, ``--episodes`` TD demonstrations (Panda) and HD demonstrations (iiwa, same
scene seeds) are generated; the HD ones are converted and labelled with the real chain
(``convert`` + ``label``: colour segmentation and registration on rendered RGB-D), which gives
their *estimated* tool trajectories. Every action rule turns a trajectory into actions:

- ``td_setpoints``: the Panda's own commanded setpoints (the reference);
- ``hd_commanded``: the iiwa's own commanded setpoints (same OSC law): perfect HD labels, so
  what separates this row from ``td_setpoints`` is the embodiment, not the labels;
- ``td/<rule>``: the rule applied to the TD demonstrations' realised poses;
- ``hd/<rule>``: the rule applied to the HD demonstrations' estimated poses;
- ``hd_oracle/<rule>``: the rule applied to the HD demonstrations' true poses.

Rules: ``next_pose_1`` (the paper's), ``next_pose_4`` (lag-matched), ``controller_inverse``,
``fitted`` (fitted on ``--fit_episodes`` *other* TD demonstrations of the task, seed + 1,
so no row is scored on the data it was fitted on) and ``ilc`` (``controller_inverse`` refined
on the Panda's simulated arm with nothing on the table, so it never sees the scene it is
scored in). Each action sequence runs on the Panda from
the demonstration's own scene (a seeded hard reset; the scene is identical for both arms):

- open loop: the actions in order, then the last one held, until success or the horizon;
- closed loop: an ideal imitator that every ``--chunk`` steps finds the demonstration frame
  nearest to the Panda's current tool state (position, rotation at 5 cm/rad and opening,
  searched from ``chunk`` frames behind the last match to ``4 chunk`` ahead, so it cannot
  jump between phases that pass the same point; of the frames within 1 mm of the nearest it
  takes the latest, so a phase where the demonstration rests cannot trap it) and plays the
  next ``chunk`` labelled actions.
  A policy that imitates its labels faces what this faces: a state off the demonstration, and
  actions that must bring it back.

Columns: success rate (with its Wilson 95% interval; also per demonstration with its scene
seed, so the verdict counts scene by scene too), steps to success / demonstration length
(median over successes), tracking error (open loop: tool vs demonstration at the same step; closed loop: tool vs the
matched frame; median / p95 mm) and setpoint error against the demonstrator's own commanded
setpoints (median / p95 mm; HD: the iiwa's commands, the same OSC law). Stages are cached in
``--workdir`` (default ``runs/executability``), so an interrupted run resumes per task.
``--rows`` runs a subset (the verdict then covers the HD rules it ran, and lists the others
under ``rules_not_run``); a later run with more rows adds only the missing ones.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flags import parse
from intervals import paired_difference, paired_sign_test, wilson

from lerobot_precise_labels.labelling.rules import benchmark_rules
from lerobot_precise_labels.sim.task_facts import all_task_facts

# every registered action rule's benchmark settings (labelling/rules/: one module per rule)
RULES = tuple(benchmark_rules(Path("action_model.json")))
ROWS_EXPECTED = ("td_setpoints", "hd_commanded", *(f"{p}/{r}" for p in ("td", "hd", "hd_oracle") for r in RULES))
# every task with a policy scale (its module's FACTS), read without the simulator
TASKS = tuple(t for t, f in all_task_facts().items() if f.policy is not None)
ROTATION_WEIGHT_M_PER_RAD = 0.05
OPENING_WEIGHT = 1.0
MATCH_TOLERANCE_M = 0.001
IMITATOR_VERSION = 2  # part of the cache name: results of another imitator are not reused


def _stats(x) -> dict:
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return {"median": None, "p95": None}
    return {"median": round(float(np.median(x)), 3), "p95": round(float(np.percentile(x, 95)), 3)}


# -- demonstrations -----------------------------------------------------------------------------
def read_demos(path: Path) -> list[dict]:
    """Per demo: scene seed, true state (T, 10) and commanded action (T, 10) from a generated file."""
    import h5py

    from lerobot_precise_labels.io.robomimic_hdf5 import demo_order

    demos = []
    with h5py.File(path, "r") as f:
        for name in demo_order(f["data"]):
            g = f["data"][name]
            state, action = demo_arrays(g)
            demos.append({"name": name, "scene_seed": int(g.attrs["scene_seed"]), "state": state, "commanded": action})
    return demos


def demo_arrays(g) -> tuple[np.ndarray, np.ndarray]:
    """One demonstration's true tool state (T, 10) and commanded action (T, 10), from its HDF5 group."""
    from lerobot_precise_labels.geometry import rot6d_from_quat_xyzw, rot6d_from_rotvec

    state = np.concatenate([g["obs/tool_pos_m"][:], rot6d_from_quat_xyzw(g["obs/tool_quat_xyzw"][:]),
                            g["obs/tool_opening_m"][:]], axis=1)
    a = g["actions"][:]
    return state, np.concatenate([a[:, :3], rot6d_from_rotvec(a[:, 3:6]), a[:, 6:7]], axis=1)


def ensure_task_data(task: str, work: Path, episodes: int, fit_episodes: int, seed: int) -> dict:
    """Generate TD/HD/fit demonstrations and the HD labels (estimated poses), once per task."""
    from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    d = work / task
    d.mkdir(parents=True, exist_ok=True)
    files = {"td": (d / "td_panda.hdf5", "panda", seed), "hd": (d / "hd_iiwa.hdf5", "iiwa", seed),
             "fit": (d / "fit_panda.hdf5", "panda", seed + 1)}
    for path, robot, s in files.values():
        if not path.exists():
            n = episodes if path.name != "fit_panda.hdf5" else fit_episodes
            generate(GenerateConfig(task=task, robot=robot, episodes=n, seed=s, output=path, workers=2),
                     show_progress=False)
    estimated = d / "hd_estimated.npz"
    if not estimated.exists():
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        converted, labelled = d / "hd_dataset", d / "hd_labelled"
        if not converted.exists():
            convert(ConvertConfig(input=files["hd"][0], output_root=converted, repo_id=f"bench/{task}_hd", role="hd",
                                  workers=2, resume=(d / "hd_dataset.partial").exists()), show_progress=False)
        if not labelled.exists():
            label_dataset(LabelConfig(input_root=converted, output_root=labelled, workers=1,
                                      resume=(d / "hd_labelled.partial").exists()), show_progress=False)
        table = LeRobotDataset(f"bench/{task}_hd", root=labelled).hf_dataset.with_format("numpy")
        ep = np.asarray(table["episode_index"]).reshape(-1)
        src = np.asarray(table["audit.source_episode"]).reshape(-1)
        state = np.asarray(table["observation.state"])
        flagged = np.asarray(table["label.flagged"]).reshape(-1)
        np.savez(estimated, **{f"demo_{int(src[ep == e][0])}": state[ep == e] for e in np.unique(ep)},
                 flagged_frames=np.array([int(flagged.sum())]))
    return {k: v[0] for k, v in files.items()} | {"estimated": estimated}


# -- rules --------------------------------------------------------------------------------------
def rule_configs(model_path: Path) -> dict:
    """The rules the benchmark runs, by name (``model_path``: the model fitted on the task's TD data)."""
    return benchmark_rules(model_path)


def actions_for(state: np.ndarray, rule) -> np.ndarray:
    """The label construction the labeller uses (state track -> actions), for one rule."""
    from lerobot_precise_labels.labelling.episode import LabellerConfig, labels_from_ground_truth

    return labels_from_ground_truth(state, LabellerConfig(action=rule)).action.astype(np.float64)


def _actions_job(job: tuple) -> np.ndarray:
    return actions_for(*job)


def fit_rule(task_files: dict, path: Path) -> dict:
    from lerobot_precise_labels.geometry import matrix_from_rot6d
    from lerobot_precise_labels.labelling.action_model import FitActionModelConfig, TdEpisode, fit_model

    demos = read_demos(task_files["fit"])
    eps = [TdEpisode(i, d["state"][:, :3], matrix_from_rot6d(d["state"][:, 3:9]), d["state"][:, 9],
                     d["commanded"][:, :3], matrix_from_rot6d(d["commanded"][:, 3:9]), d["commanded"][:, 9])
           for i, d in enumerate(demos)]
    model = fit_model(eps, [], FitActionModelConfig(), {"source": str(task_files["fit"])})
    model.save(path)
    return {"frames": model.fitted_on["frames"], "gripper_lead_frames": model.gripper_lead_frames,
            "gripper_release_lead_frames": model.gripper_release_lead_frames}


# -- rollouts on the Panda ----------------------------------------------------------------------
_ENV: dict = {}


def _env(task: str):
    if _ENV.get("task") != task:
        from lerobot_precise_labels.sim.factory import make_env

        if _ENV.get("env") is not None:
            _ENV["env"].close()
        _ENV.update(task=task, env=make_env(task, "panda", render=False, seed=0))
    return _ENV["env"]


def rollout(job: dict) -> dict:
    """One action sequence on the Panda from a scene (open or closed loop); see the docstring."""
    from lerobot_precise_labels.geometry import matrix_from_rot6d, rotation_angle_deg
    from lerobot_precise_labels.sim.episode import reset_to_scene_seed
    from lerobot_precise_labels.sim.ground_truth import tool_state
    from lerobot_precise_labels.sim.vectors import robosuite_action, state_vector

    env = _env(job["task"])
    reset_to_scene_seed(env, job["scene_seed"])
    env.sim.forward()
    actions, demo = np.asarray(job["actions"]), np.asarray(job["demo_state"])
    T, horizon, chunk = len(actions), job["horizon"], job["chunk"]
    demo_rot = matrix_from_rot6d(demo[:, 3:9])
    tracking, steps, success, match = [], None, False, 0
    plan: list[np.ndarray] = []
    for t in range(horizon):
        s = state_vector(tool_state(env.sim)).astype(np.float64)
        if job["mode"] == "open":
            if t < T:
                tracking.append(np.linalg.norm(s[:3] - demo[t, :3]))
            a = actions[min(t, T - 1)]
        else:
            if not plan:
                lo, hi = max(0, match - chunk), min(T, match + 4 * chunk + 1)
                cand = np.arange(lo, hi)
                rot_err = np.deg2rad(rotation_angle_deg(matrix_from_rot6d(s[3:9])[None], demo_rot[cand]))
                dist = (np.linalg.norm(demo[cand, :3] - s[:3], axis=1) + ROTATION_WEIGHT_M_PER_RAD * rot_err
                        + OPENING_WEIGHT * np.abs(demo[cand, 9] - s[9]))
                # the latest of the frames within MATCH_TOLERANCE_M of the nearest: in a phase where
                # the demonstration rests (a grasp closing) all its frames are equally near, and
                # taking an early one would replay the rest forever
                match = int(cand[np.flatnonzero(dist <= dist.min() + MATCH_TOLERANCE_M)[-1]])
                tracking.append(np.linalg.norm(s[:3] - demo[match, :3]))
                plan = [actions[min(match + k, T - 1)] for k in range(chunk)]
                match = min(match + chunk, T - 1)
            a = plan.pop(0)
        env.step(robosuite_action(a))
        env.sim.forward()
        if env._check_success():
            success, steps = True, t + 1
            break
    return {"key": job["key"], "scene_seed": job["scene_seed"], "success": success, "steps_over_demo": (steps / T) if success else None,
            "tracking_mm": (np.asarray(tracking) * 1000).tolist()}


def _init_worker():
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def run_task(task: str, work: Path, a, cached: dict | None = None, wanted: tuple[str, ...] = ROWS_EXPECTED) -> dict:
    from lerobot_precise_labels.sim.tasks import get_task

    t0 = time.perf_counter()
    files = ensure_task_data(task, work, a.episodes, a.fit_episodes, a.seed)
    prep_s = time.perf_counter() - t0
    model_path = work / task / "action_model.json"
    rules = rule_configs(model_path)
    fit_info = fit_rule(files, model_path) if any(r.needs_action_model for r in rules.values()) else {}
    td, hd = read_demos(files["td"]), read_demos(files["hd"])
    est = dict(np.load(files["estimated"]))
    horizon = get_task(task).horizon_steps
    # rows: name -> list of (demo, actions)
    rows: dict[str, list] = {"td_setpoints": [(d, d["commanded"]) for d in td],
                             "hd_commanded": [(d, d["commanded"]) for d in hd]}
    for name in rules:
        rows[f"td/{name}"] = [(d, d["state"]) for d in td]
        rows[f"hd/{name}"] = [({**d, "state": est[d["name"]]}, est[d["name"]]) for d in hd if d["name"] in est]
        rows[f"hd_oracle/{name}"] = [(d, d["state"]) for d in hd]
    done = (cached or {}).get("rows", {})
    # a cached result gains only its missing rows, and only those asked for
    rows = {k: v for k, v in rows.items() if k not in done and k in wanted}
    # the rules' actions, from each row's state track (in the pool: ilc simulates the arm, seconds an episode)
    todo = [(row, i) for row in rows if "/" in row for i in range(len(rows[row]))]
    with mp.get_context("spawn").Pool(a.workers, _init_worker) as pool:
        made = pool.map(_actions_job, [(rows[row][i][1], rules[row.split("/")[1]]) for row, i in todo], chunksize=1)
    for (row, i), acts in zip(todo, made, strict=True):
        rows[row][i] = (rows[row][i][0], acts)
    jobs, setpoint_err = [], {}
    for row, items in rows.items():
        errs = []
        for i, (d, acts) in enumerate(items):
            errs.append(np.linalg.norm(acts[:, :3] - d["commanded"][:, :3], axis=1) * 1000)
            for mode in ("open", "closed"):
                jobs.append({"key": (row, mode, i), "task": task, "scene_seed": d["scene_seed"], "actions": acts,
                             "demo_state": d["state"], "mode": mode, "horizon": horizon, "chunk": a.chunk})
        setpoint_err[row] = _stats(np.concatenate(errs))
    t1 = time.perf_counter()
    with mp.get_context("spawn").Pool(a.workers, _init_worker) as pool:
        results = pool.map(rollout, jobs, chunksize=1)
    rollout_s = time.perf_counter() - t1
    table: dict = dict(done)
    for row in rows:
        table[row] = {"setpoint_error_mm": setpoint_err[row]}
        for mode in ("open", "closed"):
            rs = sorted((r for r in results if r["key"][0] == row and r["key"][1] == mode), key=lambda r: r["key"][2])
            ok = [r for r in rs if r["success"]]
            table[row][mode] = {
                "success": round(len(ok) / len(rs), 3), "n": len(rs), "wilson95": wilson(len(ok), len(rs)),
                # per demonstration, in demo order, with its scene seed: HD demo i and TD demo i
                # share a scene, so rows can be compared scene by scene (the verdict's "paired")
                "outcomes": [int(r["success"]) for r in rs], "scene_seeds": [r["scene_seed"] for r in rs],
                "steps_over_demo": _stats([r["steps_over_demo"] for r in ok])["median"],
                "tracking_mm": _stats(np.concatenate([r["tracking_mm"] for r in rs]) if rs else []),
            }
    demo_len = {"td": int(np.median([len(d["state"]) for d in td])), "hd": int(np.median([len(d["state"]) for d in hd]))}
    seconds = {"data": round(prep_s, 1), "rollouts": round(rollout_s, 1)}
    if cached:
        seconds = {k: round(cached["seconds"].get(k, 0.0) + v, 1) for k, v in seconds.items()}
    return {"task": task, "horizon": horizon, "episodes": {"td": len(td), "hd": len(hd)},
            "median_demo_frames": demo_len, "hd_flagged_frames": int(est["flagged_frames"][0]), "fitted_model": fit_info,
            "rows": table, "seconds": seconds}


def noise_sensitivity(task: str, work: Path, levels_mm=(0.0, 0.1, 0.5, 1.0, 2.0), seed: int = 0) -> dict:
    """Setpoint error (median / p95 mm, against the Panda's commands) of each rule on the TD
    demonstrations' true poses plus white position noise of each level: what differentiating
    a noisy trajectory costs (no rollouts: seconds)."""
    from lerobot_precise_labels.geometry import matrix_from_rot6d
    from lerobot_precise_labels.labelling.rules import apply_window_filter

    td = read_demos(work / task / "td_panda.hdf5")
    rules = rule_configs(work / task / "action_model.json")
    out: dict = {}
    for name, rule in rules.items():
        if rule.simulates_arm:  # not a window filter alone (ilc: its start is controller_inverse's row)
            continue
        filt, out[name] = rule.window_filter(), {}
        for level in levels_mm:
            rng, errs = np.random.default_rng(seed), []
            for d in td:
                pos = d["state"][:, :3] + rng.normal(0.0, level / 1000, (len(d["state"]), 3))
                goal, _ = apply_window_filter(pos, matrix_from_rot6d(d["state"][:, 3:9]), filt)
                errs.append(np.linalg.norm(goal - d["commanded"][:, :3], axis=1) * 1000)
            out[name][str(level)] = _stats(np.concatenate(errs))
    return out


def _overlap(x: dict, y: dict) -> bool | None:
    if "wilson95" not in x or "wilson95" not in y:  # a cache written before intervals were recorded
        return None
    return bool(x["wilson95"][0] <= y["wilson95"][1] and y["wilson95"][0] <= x["wilson95"][1])


def _paired(x: dict, ref: dict) -> dict | None:
    if "outcomes" not in x or "outcomes" not in ref:
        return None
    by_seed = dict(zip(ref["scene_seeds"], ref["outcomes"], strict=True))
    pairs = [(a, by_seed[seed]) for a, seed in zip(x["outcomes"], x["scene_seeds"], strict=True) if seed in by_seed]
    mine, theirs = [bool(a) for a, _ in pairs], [bool(b) for _, b in pairs]
    test = paired_sign_test(mine, theirs)
    return {"scenes": len(pairs), "only_reference": test["y_only"], "only_this_row": test["x_only"],
            "p_two_sided": test["p_two_sided"],
            # this row's success minus the reference's, 95% (intervals.paired_difference)
            "difference_ci95": paired_difference(mine, theirs)["ci95"]}


def _steps_ratio(r: dict, ref: dict) -> float | None:
    return r["steps_over_demo"] / ref["steps_over_demo"] if r["steps_over_demo"] and ref["steps_over_demo"] else None


def _meets_target(r: dict, ref: dict) -> bool:
    """The issue's target in one loop: success within 5 points of the reference's, steps within 10%."""
    ratio = _steps_ratio(r, ref)
    return bool(r["success"] >= ref["success"] - 0.05 and ratio is not None and ratio <= 1.10)


def verdict(result: dict) -> dict:
    """Per HD rule and loop mode: the success gap (points) and the steps ratio to the TD
    reference, and whether the issue's target holds (success within 5 points, steps within
    10%); ``best``: of the rules meeting it in both modes, the one nearest to the commanded
    setpoints (lowest median setpoint error); None when no rule meets it."""
    ref = result["rows"]["td_setpoints"]
    perfect = result["rows"].get("hd_commanded")
    per_rule = {}
    run = [rule for rule in RULES if f"hd/{rule}" in result["rows"]]  # --rows may have left some out
    for rule in run:
        row = result["rows"][f"hd/{rule}"]
        per_rule[rule] = {}
        for mode in ("open", "closed"):
            r = row[mode]
            ratio = _steps_ratio(r, ref[mode])
            per_rule[rule][mode] = {
                "success_gap_points": round(100 * (r["success"] - ref[mode]["success"]), 1),
                "steps_ratio_to_td": None if ratio is None else round(ratio, 3),
                "meets_target": _meets_target(r, ref[mode]),
                # the two rates' Wilson intervals overlap: the gap is inside the noise at this n
                "gap_inside_noise": _overlap(r, ref[mode]),
                # scene by scene (same seeds): how many only the reference / only this row succeeds
                # on, and the exact sign test's p of that split
                "paired": _paired(r, ref[mode]),
                # against perfect HD labels (the iiwa's own setpoints): the labels' share of the gap
                "success_gap_to_hd_commanded_points": None if perfect is None else
                round(100 * (r["success"] - perfect[mode]["success"]), 1)}
    passing = [rule for rule in run if all(per_rule[rule][m]["meets_target"] for m in ("open", "closed"))]
    best = min(passing, key=lambda rule: result["rows"][f"hd/{rule}"]["setpoint_error_mm"]["median"], default=None)
    return {"best_hd_rule": best, "rules_meeting_target": passing, "per_rule": per_rule,
            "rules_not_run": [rule for rule in RULES if rule not in run],
            # the iiwa's own setpoints against the same target: where they miss it, no label rule
            # can be blamed for missing it (the embodiment's gap; benchmarks/embodiment_gap.py)
            "perfect_labels_meet_target": None if perfect is None else
            all(_meets_target(perfect[m], ref[m]) for m in ("open", "closed"))}


def across_tasks(results: list[dict]) -> dict:
    """Per HD rule: the tasks where it meets the target in both loops (``verdict``); the rule
    that meets it on the most tasks (ties: the lower median, over those tasks, of the median
    setpoint error); and, against each other rule, the tasks where its success differs from
    that rule's outside the noise (disjoint Wilson intervals in a loop). docs/actions.md says
    how the labeller's default follows from these."""
    meets, error = {}, {}
    for rule in RULES:
        ran = [res for res in results if rule not in res["verdict"]["rules_not_run"]]
        meets[rule] = [res["task"] for res in ran if rule in res["verdict"]["rules_meeting_target"]]
        error[rule] = float(np.median([res["rows"][f"hd/{rule}"]["setpoint_error_mm"]["median"] for res in ran])
                            ) if ran else float("inf")
    ran_on = {rule: sum(rule not in res["verdict"]["rules_not_run"] for res in results) for rule in RULES}
    complete = [rule for rule in RULES if ran_on[rule] == len(results)]  # a rule not run everywhere cannot win
    best = min(complete, key=lambda rule: (-len(meets[rule]), error[rule]), default=None)
    # against each other rule run everywhere: the tasks where the two rows' success intervals are
    # disjoint in a loop (the difference is resolved); none: the lead is inside the noise
    resolved = {rule: [res["task"] for res in results
                       if any(_overlap(res["rows"][f"hd/{best}"][m], res["rows"][f"hd/{rule}"][m]) is False
                              for m in ("open", "closed"))]
                for rule in complete if rule != best}
    return {"tasks": [res["task"] for res in results], "meets_target_on": meets, "tasks_run": ran_on,
            # null for a rule run on no task: JSON has no Infinity that other tools read
            "median_setpoint_error_mm": {k: (round(v, 3) if np.isfinite(v) else None) for k, v in error.items()},
            "most_tasks": best,
            "most_tasks_resolved_against": resolved}


def _rate(r: dict) -> str:
    lo, hi = r.get("wilson95") or wilson(round(r["success"] * r["n"]), r["n"])
    return f"{r['success']:.2f} [{lo:.2f}, {hi:.2f}]"


def markdown(results: list[dict]) -> str:
    lines = ["| task | row | open success | open steps/demo | closed success | closed steps/demo | "
             "closed tracking median / p95 mm | setpoint error median / p95 mm |", "|---|---|---|---|---|---|---|---|"]
    for res in results:
        for row, r in res["rows"].items():
            o, c, s = r["open"], r["closed"], r["setpoint_error_mm"]
            lines.append(f"| {res['task']} | {row} | {_rate(o)} | {o['steps_over_demo']} | {_rate(c)} | "
                         f"{c['steps_over_demo']} | {c['tracking_mm']['median']} / {c['tracking_mm']['p95']} | "
                         f"{s['median']} / {s['p95']} |")
    return "\n".join(lines)


@dataclass
class ExecutabilityConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    tasks: str = ",".join(TASKS)  # comma-separated
    episodes: int = 5  # TD and HD demonstrations per task
    fit_episodes: int = 5  # other TD demonstrations the fitted rule is fitted on
    chunk: int = 8  # closed loop: actions played per nearest-frame match
    seed: int = 0  # of the TD / HD scenes (the fitted rule's demonstrations use seed + 1)
    workers: int = 2  # rollout processes
    workdir: Path = Path("runs/executability")  # cached data and results, per task
    markdown: bool = False  # also print the markdown table (stderr)
    # comma-separated rows to run, each a name or a prefix ending in a slash (e.g. "td_setpoints,hd/");
    # empty: every row. A later run with more rows adds only the missing ones to the cache.
    rows: str = ""


def requested_rows(spec: str) -> tuple[str, ...]:
    """The rows that ``--rows`` names, in ``ROWS_EXPECTED``'s order; an unknown name is an error."""
    if not spec.strip():
        return ROWS_EXPECTED
    wanted = [w.strip() for w in spec.split(",") if w.strip()]
    unknown = [w for w in wanted if not any(r == w or (w.endswith("/") and r.startswith(w)) for r in ROWS_EXPECTED)]
    if unknown:
        raise SystemExit(f"--rows: unknown row(s) {unknown}; rows are {list(ROWS_EXPECTED)} "
                         "(or a prefix ending in a slash: td/, hd/, hd_oracle/)")
    if "td_setpoints" not in wanted:
        raise SystemExit("--rows: td_setpoints is the reference every verdict is measured against; include it")
    return tuple(r for r in ROWS_EXPECTED if any(r == w or (w.endswith("/") and r.startswith(w)) for w in wanted))


def main() -> None:
    a = parse(ExecutabilityConfig)
    a.workdir.mkdir(parents=True, exist_ok=True)
    wanted = requested_rows(a.rows)
    results = []
    for task in a.tasks.split(","):
        cache = a.workdir / task / f"result_chunk{a.chunk}_imitator{IMITATOR_VERSION}.json"
        res = json.loads(cache.read_text()) if cache.exists() else None
        if res is None or set(wanted) - set(res["rows"]):
            res = run_task(task, a.workdir, a, cached=res, wanted=wanted)
            res.pop("verdict", None)
            cache.write_text(json.dumps(res, indent=1))
        res["verdict"] = verdict(res)
        res["setpoint_error_mm_under_pose_noise_mm"] = noise_sensitivity(task, a.workdir)
        results.append(res)
        v = res["verdict"]
        print(f"{task}: best HD rule {v['best_hd_rule']}; meeting the target: {v['rules_meeting_target']}"
              + ("" if v["perfect_labels_meet_target"] is not False else
                 f"; the iiwa's own setpoints miss it{'' if v['rules_meeting_target'] else ' too'}"
                 " (the embodiment's gap)"), file=sys.stderr)
    summary = across_tasks(results)
    print(f"meets the target on the most tasks: {summary['most_tasks']} "
          f"({ {k: len(v) for k, v in summary['meets_target_on'].items()} } of {len(results)})", file=sys.stderr)
    print(json.dumps({"benchmark": "executability", "episodes_per_task": a.episodes, "chunk": a.chunk,
                      "across_tasks": summary, "results": results}, indent=1))
    if a.markdown:
        print(markdown(results), file=sys.stderr)


if __name__ == "__main__":
    main()
