"""Every registered task, one parametrized test each: its module's plain facts (read without the
simulator) are the registry's, and what the recipes and benchmarks read of it is there."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import fields

import pytest

from lerobot_precise_labels.sim.task_facts import TaskFacts, all_task_facts, paper_tasks, task_facts
from lerobot_precise_labels.sim.tasks import available_tasks, get_task

PAPER = ["square_d0", "coffee_d1", "stack_d0", "threading_d0", "three_piece_assembly_d0"]  # the paper's columns


@pytest.mark.parametrize("task", available_tasks())
def test_a_tasks_facts_read_without_the_simulator_are_its_registry_entry(task):
    spec = get_task(task)
    assert all_task_facts()[task] == spec.facts
    for name in (spec.task_id, *spec.aliases):
        assert task_facts(name).task_id == spec.task_id
    assert spec.horizon_steps > 0 and spec.object_bodies and spec.instruction
    if spec.paper_name:  # what the recipes and the paper table need of a paper task
        assert spec.paper_name in (spec.task_id, *spec.aliases)
        assert spec.frames_per_episode and spec.frames_source.startswith("measured")
        assert spec.policy is not None and spec.policy.demos >= 50


def test_the_registry_and_the_literal_reader_know_the_same_tasks_and_the_papers_order():
    assert sorted(all_task_facts()) == available_tasks()
    assert [f.paper_name for f in paper_tasks()] == PAPER
    spec = get_task("lift")
    assert all(getattr(spec, f.name) == getattr(spec.facts, f.name) for f in fields(TaskFacts))
    with pytest.raises(AttributeError, match="no attribute 'horizon'"):
        spec.horizon  # noqa: B018


def test_reading_the_facts_loads_no_simulator():
    code = ("import sys\nfrom lerobot_precise_labels.sim.task_facts import all_task_facts\n"
            "assert len(all_task_facts()) >= 6\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'robosuite', 'mujoco', 'torch', 'lerobot'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


def test_a_facts_literal_that_is_not_a_literal_or_has_an_unknown_key_is_refused(tmp_path):
    from lerobot_precise_labels.sim.task_facts import read_facts

    bad = tmp_path / "t.py"
    bad.write_text('H = 3\nFACTS = {"task_id": "t", "horizon_steps": H}\n')
    with pytest.raises(ValueError, match=r"t.py: FACTS must be a literal"):
        read_facts(bad)
    bad.write_text('FACTS = {"task_id": "t", "horizon_steps": 3, "horizon": 4}\n')
    with pytest.raises(ValueError, match=r"unknown task facts \['horizon'\]"):
        read_facts(bad)
