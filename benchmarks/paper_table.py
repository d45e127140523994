"""The paper's table on its five tasks: N TD, N HD, N/4 TD and N/4 TD + 2N HD, one resumable command.

    uv run python benchmarks/paper_table.py [--tasks=stack,coffee_d1,...] [--rows=td,hd,td_quarter,mix]
        [--workdir=runs/paper_table] [--status=true] [--report_only=true] [--parallel=2]

Per task, the rows are low-dim diffusion policies trained and evaluated by
``benchmarks/policy_lowdim.py`` (its chain, its configuration, its workdir layout under
``<workdir>/<task>``), at the task's declared scale N (``TASK_DEFAULTS``: the TD set that clears
80%, where one is known):

- ``td``: N TD demonstrations (Panda);
- ``hd``: N HD demonstrations (iiwa, the default action rule, estimated poses);
- ``td_quarter``: N/4 of the TD demonstrations;
- ``mix``: those N/4 TD + 2N HD demonstrations (the first N of which are the ``hd`` row's).

Every row is evaluated on the training-time scenes (the curve) and then on a held-out block of
``--heldout_rollouts`` Panda scenes, declared in ``docs/predeclared/`` before the task's first
training; the held-out block decides. Every stage (data, labels, each mix, each training, each
evaluation block) is skipped when done and resumed when interrupted, and is recorded with its
time in ``<workdir>/<task>/stages.json``: ``--status=true`` prints what is done, running and left
without running anything. After a run (or with ``--report_only=true``) the table is written as a
new dated report, ``docs/results/<date>-paper_table.md`` with its JSON beside it (an earlier
report is never overwritten: a second one the same day gets a suffix), from whatever rows are
finished; a row that is not is shown as missing.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from flags import parse, quiet_libraries
from intervals import paired_difference, paired_ratio, paired_sign_test, wilson
from policy_lowdim import (
    HELDOUT_SOURCE,
    SETS,
    TASK_DEFAULTS,
    PolicyLowdimConfig,
    heldout_blocks,
    parse_log,
    resolve,
    trained_steps,
)
from stagebook import DONE, LEFT, RUNNING, StageBook

PAPER_TASKS = ("square", "stack", "coffee_d1", "threading_d0", "three_piece_assembly_d0")
# row -> (policy_lowdim's set, label)
ROWS = {"td": ("td", "N TD"), "hd": ("hd_best", "N HD"), "td_quarter": ("td_small", "N/4 TD"),
        "mix": ("td_small_hd_best", "N/4 TD + 2N HD")}
# the paper's success rates (image diffusion policy; 200 TD, 0 TD + 200 HD, 50 TD + 400 HD)
PAPER = {"td": {"square": 0.98, "coffee_d1": 0.76, "stack": 1.00, "threading_d0": 0.96, "three_piece_assembly_d0": 0.78},
         "hd": {"square": 0.86, "coffee_d1": 0.70, "stack": 0.76, "threading_d0": 0.02, "three_piece_assembly_d0": 0.74},
         "mix": {"square": 0.94, "coffee_d1": 0.88, "stack": 0.94, "threading_d0": 0.96,
                 "three_piece_assembly_d0": 0.82}}
PAPER_ROW_NAMES = {"td": "200 TD", "hd": "0 TD + 200 HD", "mix": "50 TD + 400 HD"}


@dataclass
class PaperTableConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    tasks: str = ",".join(PAPER_TASKS)  # comma-separated, run in this order; lift is the quick check
    rows: str = ",".join(ROWS)  # comma-separated, of td, hd, td_quarter, mix
    workdir: Path = Path("runs/paper_table")  # one folder per task below it
    status: bool = False  # print what is done, running and left, and run nothing
    report_only: bool = False  # write the dated report from what is finished, and run nothing
    report: bool = True  # write the dated report after the run
    report_dir: Path = Path("docs/results")
    heldout_rollouts: int = 100  # scenes of the decisive held-out block (seeds after the training-time ones)
    parallel: int = 2  # trainings at a time, one torch thread each
    eval_batch: int = 5
    # a task's N (its TD set), e.g. stack=100,coffee_d1=50 (default: TASK_DEFAULTS)
    scale: str = ""
    # the configuration of every row; unset: the task's own (TASK_DEFAULTS). Tiny values make a
    # test of the runner itself, never a result
    steps: int | None = None
    eval_every: int | None = None
    rollouts: int = 50
    down_dims: str | None = None

    def __post_init__(self):
        bad = [r for r in self.row_list() if r not in ROWS]
        if bad:
            raise ValueError(f"--rows: unknown {bad}; choose from {', '.join(ROWS)}")
        for t in self.task_list():
            if t not in TASK_DEFAULTS:
                raise ValueError(f"--tasks: {t!r} has no declared scale; known: {', '.join(TASK_DEFAULTS)}")
        self.scales()

    def task_list(self) -> list[str]:
        from policy_lowdim import canonical_task

        return [canonical_task(t) for t in self.tasks.split(",") if t.strip()]

    def row_list(self) -> list[str]:
        return [r.strip() for r in self.rows.split(",") if r.strip()]

    def scales(self) -> dict[str, int]:
        from policy_lowdim import canonical_task

        out = {}
        for item in filter(None, (x.strip() for x in self.scale.split(","))):
            task, _, value = item.partition("=")
            if not value.isdigit() or int(value) < 1:
                raise ValueError(f"--scale: {item!r}: give task=N with N >= 1 (N/4 is rounded up to one)")
            out[canonical_task(task)] = int(value)
        return out


def task_config(a: PaperTableConfig, task: str) -> PolicyLowdimConfig:
    """policy_lowdim's configuration of one task's rows."""
    n = a.scales().get(task) or TASK_DEFAULTS[task]["demos"]
    return PolicyLowdimConfig(task=task, td_episodes=n, small_td_episodes=max(1, n // 4), mix_hd_episodes=2 * n,
                              steps=a.steps, down_dims=a.down_dims, eval_every=a.eval_every, rollouts=a.rollouts,
                              heldout_rollouts=str(a.heldout_rollouts), eval_batch=a.eval_batch,
                              sets=",".join(ROWS[r][0] for r in a.row_list()), parallel=a.parallel,
                              workdir=a.workdir / task)


def stage_plan(a: PaperTableConfig, task: str) -> list[dict]:
    """Every stage of one task's rows, in the order they run: name, output, and for a training
    its steps done and due."""
    plan = resolve(task_config(a, task))
    cfg, work = plan.config, plan.work
    best = plan.labelled["best"]
    stages = [{"name": "td.generate", "output": work / "td.hdf5"}, {"name": "td.convert", "output": work / "td"}]
    blocks = (("hd", best), ("hd_more", plan.labelled["best_more"]))[:len(plan.hd_blocks)]
    if any(SETS[ROWS[r][0]].hd for r in a.row_list()):
        for prefix, labels in blocks:
            stages += [{"name": f"{prefix}.generate", "output": work / f"{prefix}.hdf5"},
                       {"name": f"{prefix}.convert", "output": work / prefix},
                       {"name": f"{prefix}.label.{best.name.removeprefix('hd_')}", "output": labels},
                       {"name": f"{prefix}.eval_labels", "output": labels / "meta" / "label_accuracy.json"}]
    first_heldout = cfg.seed + 1000 + cfg.rollouts
    for row in a.row_list():
        run = plan.runs[ROWS[row][0]]
        stages.append({"name": f"mix.{run}", "output": work / "mix" / run, "row": row})
        out = work / "train" / run
        stages.append({"name": f"train.{run}", "output": out, "row": row, "steps_done": trained_steps(out),
                       "steps": cfg.steps})
        for first, size in heldout_blocks(first_heldout, (a.heldout_rollouts,)):
            name = f"{run}_from{first}_n{size}"
            stages.append({"name": f"heldout.{name}", "output": work / "heldout" / name / "eval_info.json",
                           "row": row})
    return stages


def stage_states(a: PaperTableConfig, task: str) -> list[dict]:
    """:func:`stage_plan` with each stage's state (done, running, interrupted, failed, left) and seconds."""
    book = StageBook(a.workdir / task).read()
    out = []
    for s in stage_plan(a, task):
        rec = book.get(s["name"])
        state = rec.state if rec else LEFT
        complete = s["output"].exists() and ("steps" not in s or s["steps_done"] >= s["steps"])
        if complete and state != RUNNING:
            state = DONE  # made before stages were recorded, or by a run that recorded it elsewhere
        elif not complete and state == DONE:
            state = LEFT  # its output was deleted since
        out.append({**s, "state": state, "seconds": rec.seconds if rec else None, "runs": rec.runs if rec else 0,
                    "error": rec.error if rec else None})
    return out


def _fmt_seconds(s: float | None) -> str:
    if s is None:
        return ""
    return f"{s / 60:.1f} min" if s >= 60 else f"{s:.0f} s"


def print_status(a: PaperTableConfig) -> None:
    for task in a.task_list():
        states = stage_states(a, task)
        counts = {k: sum(s["state"] == k for s in states) for k in ("done", "running", "interrupted", "failed", "left")}
        print(f"{task} ({a.workdir / task}): " + ", ".join(f"{v} {k}" for k, v in counts.items() if v))
        for s in states:
            steps = f" {s['steps_done']}/{s['steps']} steps" if "steps" in s else ""
            took = f" {_fmt_seconds(s['seconds'])}" if s["seconds"] else ""
            runs = f" ({s['runs']} runs)" if s["runs"] > 1 else ""
            err = f"  error: {s['error']}" if s["state"] == "failed" and s["error"] else ""
            print(f"  {s['state']:<11} {s['name']}{steps}{took}{runs}{err}")


def read_row(a: PaperTableConfig, task: str, row: str) -> dict | None:
    """One row's results from its files (None: not trained yet): the training-time curve and
    scenes, and each finished held-out block's per-scene outcomes."""
    plan = resolve(task_config(a, task))
    cfg, work = plan.config, plan.work
    run = plan.runs[ROWS[row][0]]
    log = work / "train" / f"{run}.log"
    if trained_steps(work / "train" / run) < cfg.steps or not log.exists():
        return None
    parsed = parse_log(log)
    curve = {str(k): v / 100.0 for k, v in sorted(parsed["curve"].items())}
    final = parsed["episodes"].get(max(parsed["curve"]), []) if parsed["curve"] else []
    heldout = None
    for first, size in heldout_blocks(cfg.seed + 1000 + cfg.rollouts, (a.heldout_rollouts,)):
        dest = work / "heldout" / f"{run}_from{first}_n{size}"
        if (dest / "eval_info.json").exists() and (dest / HELDOUT_SOURCE).exists():
            info = json.loads((dest / "eval_info.json").read_text())
            scenes = [bool(x) for t in info.get("per_task", []) for x in t["metrics"]["successes"]]
            if len(scenes) == size:
                heldout = {"seeds": [first, first + size - 1], "scenes": scenes}
    return {"run": run, "curve": curve, "training_time_scenes": final, "heldout": heldout,
            "td_episodes": plan.mix_args(ROWS[row][0])[1], "hd_episodes": plan.mix_args(ROWS[row][0])[3],
            "update_s_per_step": parsed["update_s_per_step"], "data_s_per_step": parsed["data_s_per_step"]}


def _rate(scenes: list[bool]) -> dict:
    return {"successes": sum(scenes), "rollouts": len(scenes), "success_rate": round(sum(scenes) / len(scenes), 4),
            "wilson95": wilson(sum(scenes), len(scenes))}


def compare(x: list[bool], y: list[bool], reference_rate: float) -> dict:
    """The pre-declared tests of x against y (docs/predeclared/): the paired difference with its
    interval, the exact sign test, the ratio with its interval, and whether x is within 10% of
    the reference rate (the lower bound above -0.1 x reference, in points)."""
    diff, sign, ratio = paired_difference(x, y), paired_sign_test(x, y), paired_ratio(x, y)
    within = diff["ci95"][0] > -0.1 * reference_rate
    if within:
        verdict = "shown: within 10% of the reference"
    elif sign["p_two_sided"] < 0.05:
        verdict = "below" if diff["difference"] < 0 else "above"
    else:
        verdict = "not resolved"
    return {"difference": diff["difference"], "difference_ci95": diff["ci95"], "ratio": ratio["ratio"],
            "ratio_ci95": ratio["ci95"], "won": sign["x_only"], "lost": sign["y_only"],
            "p_two_sided": sign["p_two_sided"], "verdict": verdict}


def task_results(a: PaperTableConfig, task: str) -> dict:
    plan = resolve(task_config(a, task))
    rows = {r: read_row(a, task, r) for r in a.row_list()}
    states = stage_states(a, task)
    cost = {}
    for r in a.row_list():
        cost[r] = round(sum(s["seconds"] or 0.0 for s in states if s.get("row") == r), 1)
    data_s = round(sum(s["seconds"] or 0.0 for s in states if "row" not in s), 1)
    out = {"task": task, "n": plan.n, "td_quarter": plan.k, "mix_hd": plan.n_mix_hd, "steps": plan.config.steps,
           "eval_every": plan.config.eval_every, "down_dims": list(plan.config.down_dims),
           "training_time_rollouts": plan.config.rollouts, "rows": {}, "comparisons": {},
           "seconds": {"data": data_s, "rows": cost}}
    held = {}
    for r, res in rows.items():
        if res is None:
            out["rows"][r] = None
            continue
        entry = {k: v for k, v in res.items() if k not in ("training_time_scenes", "heldout")}
        if res["training_time_scenes"]:
            entry["training_time"] = {**_rate(res["training_time_scenes"]),
                                      "success_by_scene": "".join("1" if x else "0" for x in res["training_time_scenes"])}
        if res["heldout"]:
            held[r] = res["heldout"]["scenes"]
            entry["heldout"] = {"seeds": res["heldout"]["seeds"], **_rate(held[r]),
                                "success_by_scene": "".join("1" if x else "0" for x in held[r])}
        out["rows"][r] = entry
    if "td" in held:
        td_rate = sum(held["td"]) / len(held["td"])
        out["reference_arm_works"] = td_rate >= 0.8
        for key, (x, y) in {"hd_over_td": ("hd", "td"), "mix_vs_td": ("mix", "td"),
                            "mix_vs_td_quarter": ("mix", "td_quarter")}.items():
            if x in held and y in held:
                ref = sum(held[y]) / len(held[y])
                c = compare(held[x], held[y], ref)
                if key == "mix_vs_td_quarter":  # P3 is a difference test, not a "within 10%" one
                    c["verdict"] = ("the mix beats the small TD set" if c["p_two_sided"] < 0.05 and c["difference"] > 0
                                    else "not resolved")
                if not out["reference_arm_works"] and key != "mix_vs_td_quarter":
                    c["verdict"] += " (reference arm under 80%: no target is called met)"
                out["comparisons"][key] = c
    return out


def executability_reference(report_dir: Path, tasks: list[str]) -> dict | None:
    """Per task, the latest ``*-executability.json`` report's open-loop replays on the Panda
    (benchmarks/executability.py: no policy): the Panda's own setpoints, the iiwa's own
    setpoints (perfect HD labels: the embodiment's gap alone) and the default rule on the HD
    labels, open and closed loop. None: no such report."""
    from lerobot_precise_labels.labelling.rules import DEFAULT_RULE

    found = sorted(report_dir.glob("*-executability*.json"))
    if not found:
        return None
    doc = json.loads(found[-1].read_text())
    out = {"source": found[-1].name, "rule": DEFAULT_RULE, "tasks": {}}

    def rate(row: dict | None, loop: str) -> dict | None:
        e = (row or {}).get(loop)
        return {"successes": round(e["success"] * e["n"]), "n": e["n"], "wilson95": e["wilson95"]} if e else None

    for res in doc.get("results", []):
        if res["task"] in tasks:
            rows = res["rows"]
            out["tasks"][res["task"]] = {
                "episodes": res["episodes"], "td_setpoints_open": rate(rows.get("td_setpoints"), "open"),
                "hd_commanded_open": rate(rows.get("hd_commanded"), "open"),
                "hd_rule_open": rate(rows.get(f"hd/{DEFAULT_RULE}"), "open"),
                "hd_rule_closed": rate(rows.get(f"hd/{DEFAULT_RULE}"), "closed")}
    return out


def _replay_cell(e: dict | None) -> str:
    return f"{e['successes']}/{e['n']} [{e['wilson95'][0]:.2f}, {e['wilson95'][1]:.2f}]" if e else "not run"


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _cell(entry: dict | None) -> str:
    """The held-out result; a row trained but not yet evaluated there shows its training-time
    scenes, said so (they are not the decisive block)."""
    if entry and "heldout" in entry:
        e = entry["heldout"]
        return f"{e['successes']}/{e['rollouts']} [{e['wilson95'][0]:.2f}, {e['wilson95'][1]:.2f}]"
    if entry and "training_time" in entry:
        e = entry["training_time"]
        return (f"held-out block missing; training-time scenes {e['successes']}/{e['rollouts']} "
                f"[{e['wilson95'][0]:.2f}, {e['wilson95'][1]:.2f}]")
    return "missing"


def format_report(doc: dict) -> str:
    tasks = [t["task"] for t in doc["tasks"]]
    by = {t["task"]: t for t in doc["tasks"]}
    lines = [f"# The paper's table, low-dim, {doc['date']}", "",
             f"- Command: `{doc['command']}`",
             f"- Commit: `{doc['commit']}`{' (with uncommitted changes)' if doc['dirty'] else ''}",
             f"- Machine: {doc['machine']}",
             f"- Pre-declared: {', '.join(f'[{p}](../predeclared/{p})' for p in doc['predeclared']) or 'none found'}",
             "", "Held-out Panda scenes, success with Wilson 95% (the paper's image-policy figure in brackets, "
             "its rows being 200 TD, 0 TD + 200 HD and 50 TD + 400 HD). \"missing\": not finished yet.", "",
             "| row | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
    for r in doc["rows"]:
        cells = []
        for t in tasks:
            cell = _cell(by[t]["rows"].get(r))
            paper = PAPER.get(r, {}).get(t)
            cells.append(cell + (f" ({paper:.2f})" if paper is not None else ""))
        lines.append(f"| {ROWS[r][1]} | " + " | ".join(cells) + " |")
    lines += ["", "## Scale and configuration", "", "| task | N | N/4 | 2N | steps | evaluated at | U-Net | held-out seeds |",
              "|---|---|---|---|---|---|---|---|"]
    for t in doc["tasks"]:
        seeds = next((e["heldout"]["seeds"] for e in t["rows"].values() if e and "heldout" in e), None)
        lines.append(f"| {t['task']} | {t['n']} | {t['td_quarter']} | {t['mix_hd']} | {t['steps']} | every "
                     f"{t['eval_every']} on {t['training_time_rollouts']} scenes | {'/'.join(map(str, t['down_dims']))} "
                     f"| {f'{seeds[0]}-{seeds[1]}' if seeds else 'not run yet'} |")
    lines += ["", "## Comparisons on the held-out block (the pre-declared tests)", "",
              "| task | comparison | ratio [95%] | difference [95%] | won / lost | sign test p | verdict |",
              "|---|---|---|---|---|---|---|"]
    names = {"hd_over_td": "HD / TD", "mix_vs_td": "N/4 TD + 2N HD against N TD",
             "mix_vs_td_quarter": "N/4 TD + 2N HD against N/4 TD"}
    for t in doc["tasks"]:
        for key, c in t["comparisons"].items():
            ratio = f"{c['ratio']:.2f} [{c['ratio_ci95'][0]:.2f}, {c['ratio_ci95'][1]:.2f}]" if c["ratio"] else "-"
            lines.append(f"| {t['task']} | {names[key]} | {ratio} | {100 * c['difference']:+.0f} points "
                         f"[{100 * c['difference_ci95'][0]:+.1f}, {100 * c['difference_ci95'][1]:+.1f}] | "
                         f"{c['won']} / {c['lost']} | {c['p_two_sided']:.2g} | {c['verdict']} |")
        if "reference_arm_works" in t and not t["reference_arm_works"]:
            lines.append(f"| {t['task']} | TD on the block | | | | | under 80%: the experiment cannot tell |")
    lines += ["", "## Success against training step (training-time scenes)", "", "| task | row | curve | update / data s per step |",
              "|---|---|---|---|"]
    for t in doc["tasks"]:
        for r, e in t["rows"].items():
            if e:
                curve = ", ".join(f"{int(s) // 1000}k: {v:.0%}" for s, v in e["curve"].items())
                times = (f"{e['update_s_per_step']:.3f} / {e['data_s_per_step']:.3f}"
                         if e.get("update_s_per_step") else "")
                lines.append(f"| {t['task']} | {ROWS[r][1]} | {curve} | {times} |")
    ex = doc.get("executability")
    lines += ["", "## The executability reference (replays on the Panda, no policy)", ""]
    if not ex or not ex["tasks"]:
        lines.append("No `*-executability.json` report in docs/results covers these tasks (`benchmarks/executability.py`).")
    else:
        lines += [f"From [{ex['source']}]({ex['source']}): each demonstration's actions replayed on the Panda in "
                  "its own scene. The iiwa's own setpoints are perfect HD labels, so what they lose against the "
                  "Panda's is the embodiment's gap (the piece sits differently in the two hands), which no "
                  "labelling can close; a policy that observes the objects may.", "",
                  f"| task | demos | Panda's setpoints, open loop | iiwa's setpoints, open loop | {ex['rule']} on the HD "
                  "labels, open / closed loop |", "|---|---|---|---|---|"]
        for t in tasks:
            e = ex["tasks"].get(t)
            if e:
                lines.append(f"| {t} | {e['episodes']} | {_replay_cell(e['td_setpoints_open'])} | "
                             f"{_replay_cell(e['hd_commanded_open'])} | {_replay_cell(e['hd_rule_open'])} / "
                             f"{_replay_cell(e['hd_rule_closed'])} |")
            else:
                lines.append(f"| {t} | - | not in that report | | |")
    lines += ["", "## Cost (seconds recorded by the stages, summed over interrupted runs)", "",
              "| task | data (shared by the rows) | " + " | ".join(ROWS[r][1] for r in doc["rows"]) + " |",
              "|---|---|" + "---|" * len(doc["rows"])]
    for t in doc["tasks"]:
        lines.append(f"| {t['task']} | {_fmt_seconds(t['seconds']['data'] or None) or '-'} | "
                     + " | ".join(_fmt_seconds(t["seconds"]["rows"].get(r) or None) or "-" for r in doc["rows"]) + " |")
    lines.append("")
    return "\n".join(lines)


def new_report_path(report_dir: Path, date: str) -> Path:
    """``<date>-paper_table.md``, or with ``-2``, ``-3`` ... when that day's report exists: a new
    run never overwrites an earlier report."""
    path, i = report_dir / f"{date}-paper_table.md", 2
    while path.exists() or path.with_suffix(".json").exists():
        path, i = report_dir / f"{date}-paper_table-{i}.md", i + 1
    return path


def _declared_task(filename: str) -> str:
    """The task a ``<task or alias>_table.md`` declaration is for (``coffee_table.md``: coffee_d1)."""
    from policy_lowdim import canonical_task

    return canonical_task(filename.removesuffix("_table.md"))


def write_report(a: PaperTableConfig, argv: list[str]) -> Path:
    now = datetime.now(UTC)
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else ""
    predeclared = sorted(p.name for p in Path("docs/predeclared").glob("*_table.md")
                         if _declared_task(p.name) in a.task_list())
    doc = {"benchmark": "paper_table", "date": now.strftime("%Y-%m-%d"), "written_utc": now.isoformat(timespec="seconds"),
           "command": " ".join(["python benchmarks/paper_table.py", *argv]), "commit": _git("rev-parse", "HEAD"),
           "dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
           "machine": f"{os.cpu_count()} cores, {cpu}, {platform.platform()}", "predeclared": predeclared,
           "rows": a.row_list(), "paper": PAPER, "tasks": [task_results(a, t) for t in a.task_list()],
           "executability": executability_reference(a.report_dir, a.task_list())}
    a.report_dir.mkdir(parents=True, exist_ok=True)
    path = new_report_path(a.report_dir, doc["date"])
    path.with_suffix(".json").write_text(json.dumps(doc, indent=1))
    path.write_text(format_report(doc))
    return path


def main() -> None:
    argv = sys.argv[1:]
    a = parse(PaperTableConfig, quiet=False)  # quieting the libraries imports torch: --status needs none
    if a.status:
        print_status(a)
        return
    quiet_libraries()
    if not a.report_only:
        from policy_lowdim import run_sets

        for task in a.task_list():
            t0 = time.perf_counter()
            run_sets(task_config(a, task))
            print(f"{task}: rows done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if a.report or a.report_only:
        print(write_report(a, argv))


if __name__ == "__main__":
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    main()
