"""The paper-table runner's bookkeeping: stages recorded across real processes (killed ones
included), ``--status`` without the heavy libraries, resuming a finished or half-finished table
without redoing its stages, and dated reports that never overwrite each other. Tiny settings:
these test the runner, never a result."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import BENCHMARKS

ROOT = BENCHMARKS.parent


def _bench(*args: str, timeout: int = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCHMARKS / "paper_table.py"), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def _book_child(workdir: Path, seconds: float) -> str:
    return textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(BENCHMARKS)!r})
        from stagebook import StageBook
        with StageBook({str(workdir)!r}).stage("train.x"):
            print("started", flush=True)
            time.sleep({seconds})
    """)


def test_stage_book_sees_a_killed_stage_and_sums_its_resumed_time(tmp_path):
    sys.path.insert(0, str(BENCHMARKS))
    try:
        from stagebook import StageBook
    finally:
        sys.path.remove(str(BENCHMARKS))
    child = subprocess.Popen([sys.executable, "-c", _book_child(tmp_path, 60)], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "started"
    time.sleep(0.5)
    rec = StageBook(tmp_path).read()["train.x"]
    assert (rec.state, rec.pid, rec.runs) == ("running", child.pid, 1) and rec.seconds >= 0.4
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    rec = StageBook(tmp_path).read()["train.x"]
    assert rec.state == "interrupted" and rec.runs == 1
    # the next invocation resumes it and finishes: done, two runs, the killed run's time not counted
    # twice nor lost (a killed run cannot record its end; only finished runs add seconds)
    subprocess.run([sys.executable, "-c", _book_child(tmp_path, 0.3)], check=True, capture_output=True)
    rec = StageBook(tmp_path).read()["train.x"]
    assert (rec.state, rec.runs, rec.pid) == ("done", 2, None) and 0.3 <= rec.seconds < 5
    # a failing stage keeps its error
    book = StageBook(tmp_path)
    with pytest.raises(SystemExit), book.stage("heldout.y"):
        raise SystemExit("lerobot-eval failed (1)")
    assert book.read()["heldout.y"].state == "failed" and "lerobot-eval failed" in book.read()["heldout.y"].error


def test_status_lists_every_stage_and_loads_no_heavy_library(tmp_path):
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(BENCHMARKS)!r})
        sys.argv = ["paper_table.py", "--status=true", "--workdir={tmp_path}", "--tasks=stack_d0,coffee_d1"]
        import paper_table
        paper_table.main()
        heavy = sorted({{m.split(".")[0] for m in sys.modules}} & {{"torch", "lerobot", "robosuite", "mujoco", "open3d"}})
        print("HEAVY", heavy)
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert "HEAVY []" in out
    stack = out.split("coffee_d1 (")[0]
    assert stack.startswith("stack (") and "22 left" in stack.splitlines()[0]
    for stage in ("td.generate", "hd.convert", "hd.label.controller_inverse", "hd_more.generate",
                  "hd_more.label.controller_inverse", "train.stack_100td_0hd 0/24000 steps",
                  "train.stack_0td_100hd_hd_best 0/24000 steps", "mix.stack_25td_200hd",
                  "heldout.stack_25td_0hd_from1050_n100"):
        assert f"left        {stage}" in stack
    # outputs made without a record count as done; a training short of its steps does not
    (tmp_path / "stack").mkdir()
    (tmp_path / "stack" / "td.hdf5").write_bytes(b"")
    step = tmp_path / "stack" / "train" / "stack_100td_0hd" / "checkpoints" / "last" / "training_state"
    step.mkdir(parents=True)
    (step / "training_step.json").write_text(json.dumps({"step": 12000}))
    out = _bench("--status=true", f"--workdir={tmp_path}", "--tasks=stack").stdout
    assert "done        td.generate" in out and "left        train.stack_100td_0hd 12000/24000 steps" in out


def test_flags_refuse_unknown_rows_tasks_and_scales():
    for bad, says in (("--rows=td,hd_only", "--rows: unknown ['hd_only']"), ("--tasks=pour", "'pour' has no declared scale"),
                      ("--scale=stack=0", "--scale: 'stack=0'")):
        r = _bench("--status=true", bad)
        assert r.returncode != 0 and says in r.stderr, r.stderr


@pytest.mark.e2e
@pytest.mark.timeout(1200)
def test_a_tiny_table_runs_resumes_and_reports_without_overwriting(lift_td_hd, tmp_path):
    """Two TD rows of lift at 2 training steps and 1 scene: real lerobot-train / lerobot-eval."""
    work = tmp_path / "table"
    (work / "lift").mkdir(parents=True)
    shutil.copy(lift_td_hd["td"].parent / "lift_panda.hdf5", work / "lift" / "td.hdf5")
    shutil.copytree(lift_td_hd["td"], work / "lift" / "td")
    reports = tmp_path / "reports"
    flags = ["--tasks=lift", "--rows=td,td_quarter", "--scale=lift=3", "--steps=2", "--eval_every=2", "--rollouts=1",
             "--heldout_rollouts=1", "--eval_batch=1", "--down_dims=16,32", f"--workdir={work}",
             f"--report_dir={reports}"]
    first = _bench(*flags)
    assert first.returncode == 0, first.stderr[-3000:]
    book = json.loads((work / "lift" / "stages.json").read_text())
    for name in ("mix.lift_3td_0hd", "train.lift_3td_0hd", "heldout.lift_3td_0hd_from1001_n1",
                 "train.lift_1td_0hd", "heldout.lift_1td_0hd_from1001_n1"):
        assert book[name]["state"] == "done" and book[name]["runs"] == 1 and book[name]["seconds"] > 0, name
    status = _bench("--status=true", *flags).stdout
    assert "lift (" in status and "left" not in status and "done        train.lift_3td_0hd 2/2 steps" in status
    [report] = sorted(reports.glob("*-paper_table.md"))
    doc = json.loads(report.with_suffix(".json").read_text())
    row = doc["tasks"][0]["rows"]["td"]
    assert row["heldout"]["rollouts"] == 1 and row["heldout"]["seeds"] == [1001, 1001] and row["td_episodes"] == 3
    assert doc["tasks"][0]["rows"]["td_quarter"]["td_episodes"] == 1
    assert "| N TD | " in report.read_text() and "(paper" not in report.read_text()
    # a lost evaluation block is redone, and nothing else: the trainings are not repeated
    shutil.rmtree(work / "lift" / "heldout" / "lift_3td_0hd_from1001_n1")
    second = _bench(*flags)
    assert second.returncode == 0, second.stderr[-3000:]
    book = json.loads((work / "lift" / "stages.json").read_text())
    assert book["heldout.lift_3td_0hd_from1001_n1"]["runs"] == 2
    assert book["train.lift_3td_0hd"]["runs"] == 1 and book["heldout.lift_1td_0hd_from1001_n1"]["runs"] == 1
    reports_now = sorted(p.name for p in reports.glob("*.md"))
    assert len(reports_now) == 2 and report.name in reports_now and any(n.endswith("-paper_table-2.md") for n in reports_now)


def test_the_report_carries_the_latest_executability_reference(tmp_path):
    """The executability reference beside the policy rows (issue 40, section 3): per task, the
    Panda's and the iiwa's own setpoints and the default rule replayed on the Panda, read from
    the latest ``*-executability.json`` report (an older one is not read)."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import paper_table
    finally:
        sys.path.remove(str(BENCHMARKS))
    from lerobot_precise_labels.labelling.rules import DEFAULT_RULE

    assert paper_table.executability_reference(tmp_path, ["stack"]) is None

    def replay(success, n):
        return {"success": success, "n": n, "wilson95": [round(success - 0.2, 2), 1.0]}

    def report(td, hd):
        rows = {"td_setpoints": {"open": replay(td, 5)}, "hd_commanded": {"open": replay(hd, 5)},
                f"hd/{DEFAULT_RULE}": {"open": replay(0.8, 5), "closed": replay(0.6, 5)}}
        return {"benchmark": "executability", "results": [{"task": "stack", "episodes": 5, "rows": rows},
                                                          {"task": "lift", "episodes": 5, "rows": rows}]}

    (tmp_path / "2026-12-01-executability.json").write_text(json.dumps(report(0.2, 0.2)))
    (tmp_path / "2026-12-24-executability.json").write_text(json.dumps(report(1.0, 0.4)))
    ex = paper_table.executability_reference(tmp_path, ["stack", "coffee_d1"])
    assert ex["source"] == "2026-12-24-executability.json" and list(ex["tasks"]) == ["stack"]
    e = ex["tasks"]["stack"]
    assert (e["td_setpoints_open"]["successes"], e["hd_commanded_open"]["successes"], e["hd_rule_open"]["successes"],
            e["hd_rule_closed"]["successes"]) == (5, 2, 4, 3)
    doc = {"date": "2026-12-24", "command": "x", "commit": "c", "dirty": False, "machine": "m", "predeclared": [],
           "rows": ["td"], "executability": ex,
           "tasks": [{"task": t, "n": 4, "td_quarter": 1, "mix_hd": 8, "steps": 2, "eval_every": 2,
                      "training_time_rollouts": 1, "down_dims": [16], "rows": {"td": None}, "comparisons": {},
                      "seconds": {"data": 0.0, "rows": {}}} for t in ("stack", "coffee_d1")]}
    text = paper_table.format_report(doc)
    assert "| stack | 5 | 5/5 [0.80, 1.00] | 2/5 [0.20, 1.00] | 4/5 [0.60, 1.00] / 3/5 [0.40, 1.00] |" in text
    assert "| coffee_d1 | - | not in that report | | |" in text
    assert "(2026-12-24-executability.json)" in text


def test_a_declaration_belongs_to_its_task_by_id_or_alias():
    """``docs/predeclared/<name>_table.md`` governs the task that ``<name>`` names, an alias
    included (``coffee_table.md`` is coffee_d1's), so the report links every task's declaration."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import paper_table
    finally:
        sys.path.remove(str(BENCHMARKS))
    assert [paper_table._declared_task(f) for f in ("coffee_table.md", "stack_table.md", "threading_table.md",
                                                    "three_piece_assembly_table.md")] == [
        "coffee_d1", "stack", "threading_d0", "three_piece_assembly_d0"]
    declared = {paper_table._declared_task(p.name) for p in (ROOT / "docs" / "predeclared").glob("*_table.md")}
    assert declared >= {"coffee_d1", "stack", "threading_d0", "three_piece_assembly_d0"}, declared
