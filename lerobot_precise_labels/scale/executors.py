"""Run a plan's shards of episodes on datatrove: locally (default) or as a Slurm job array.

Local: datatrove's ``LocalPipelineExecutor`` runs ``tasks`` shards with ``workers`` processes
(in this process when ``workers == 1``), then ``plan.finish()`` aggregates here. Every task
runs even when some fail; the failed ones (no completion marker) are run again, alone, up to
``--scale.retries`` times; if some still fail the error names them and their logs, and
``--resume=true`` later runs only them.

Slurm: two ``SlurmPipelineExecutor`` s, the shards (an array of ``tasks``) and the finishing
job (``afterok`` on the array). datatrove writes the sbatch scripts and calls ``sbatch``;
``--scale.dry_run=true`` records the same scripts and arguments instead of submitting and
writes a ``submit.sh`` that submits them by hand.

Two datatrove internals are hooked (hence the pin ``datatrove>=0.10.1,<0.11``):
``LocalPipelineExecutor._launch_run_for_rank`` (to keep going after a failed task) and the
module function ``datatrove.executor.slurm.launch_slurm_job`` (to record, or in a dry run
replace, the sbatch calls). ``tests/test_sharded.py`` fails if either changes.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

from datatrove.executor import LocalPipelineExecutor
from datatrove.utils.logging import logger
from datatrove.utils.stats import PipelineStats

from lerobot_precise_labels.scale.config import ScaleConfig
from lerobot_precise_labels.scale.steps import (
    DETERMINISTIC_FAILURES,
    EpisodeShard,
    FinishDataset,
    deterministic_failures,
    shard_episodes,
)


class ShardsFailed(RuntimeError):
    """Some shards failed every attempt; their episodes and logs are in the message."""


def num_tasks(scale: ScaleConfig, num_episodes: int) -> int:
    """Shards to cut the episodes into: --scale.tasks (at most one per episode), default one per episode."""
    return max(1, min(scale.tasks or num_episodes, num_episodes))


def logging_root(plan, scale: ScaleConfig) -> Path:
    """datatrove's folder for this run: one per (stage, run id), so nothing stale is ever reused."""
    if scale.logging_dir is not None:
        root = scale.logging_dir
    elif scale.type == "local":
        root = plan.partial / "datatrove"
    else:
        root = plan.out.with_name(plan.out.name + ".slurm")
    return Path(root).resolve() / f"{plan.stage}_{plan.run_id}"


def forget_stale_completions(folder: Path, plan, tasks: int) -> list[int]:
    """Drop completion markers of tasks whose episodes lack their output (deleted by hand)."""
    done_dir = Path(folder) / "completions"
    if not done_dir.is_dir():
        return []
    missing, stale = set(plan.missing()), []
    for rank in range(tasks):
        marker = done_dir / f"{rank:05d}"
        if marker.exists() and missing.intersection(shard_episodes(plan.num_episodes, rank, tasks)):
            marker.unlink()
            stale.append(rank)
    return stale


def execute(plan, scale: ScaleConfig, workers: int = 1, show_progress: bool = True) -> dict:
    """Process every episode of ``plan`` on the configured executor, then finish the dataset.

    Locally, one progress bar counts the frames of finished episodes; datatrove's log lines go
    to the task logs (compat/datatrove_quiet.py).
    """
    root = logging_root(plan, scale)
    if scale.type == "local":
        run_local(plan, scale, workers, root, show_progress)
        return plan.finish()
    return submit_slurm(plan, scale, root)


class AllTasksLocalExecutor(LocalPipelineExecutor):
    """datatrove's local executor, except that one failed task does not stop the others.

    A Slurm array behaves so: each task succeeds or fails alone. datatrove has already logged
    the failure (traceback in ``logs/task_<rank>.log``) and marked nothing completed.
    """

    def _launch_run_for_rank(self, rank, ranks_q, completed=None, completed_lock=None):
        try:
            return super()._launch_run_for_rank(rank, ranks_q, completed, completed_lock)
        except Exception:  # noqa: BLE001 - the failure is recorded by the missing completion marker
            return PipelineStats()


@contextmanager
def _frame_progress(plan, desc: str, enabled: bool):
    """One tqdm bar over the plan's frames (``EpisodePlan.frames_done``: finished episodes plus
    what the workers report of the ones they are on). Counts frames, not shards or episodes, so a
    two-episode run moves."""
    if not enabled:
        yield
        return
    from tqdm import tqdm

    total = plan.total_frames()
    stop = threading.Event()

    def poll() -> None:
        with tqdm(total=total, desc=desc, unit="frame", unit_scale=False, smoothing=0.05) as bar:
            while True:
                finished = stop.wait(0.5)
                done = plan.frames_done()
                bar.update(done - bar.n)
                if finished:
                    return

    thread = threading.Thread(target=poll, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def run_local(plan, scale: ScaleConfig, workers: int, root: Path, show_progress: bool = True) -> None:
    """All shards with datatrove's local executor; failed ones retried alone; raises if any fail."""
    tasks = num_tasks(scale, plan.num_episodes)
    folder = root / f"shards_{tasks}tasks"
    forget_stale_completions(folder, plan, tasks)
    executor = AllTasksLocalExecutor(
        pipeline=[EpisodeShard(plan)], tasks=tasks, workers=max(1, min(workers, tasks)), logging_dir=str(folder),
        # spawn: each worker builds its own simulator / GL context / Open3D state
        start_method="spawn",
    )
    failed: list[int] = []
    try:
        with _frame_progress(plan, f"{plan.stage} {plan.partial.name.removesuffix('.partial')}", show_progress):
            shutil.rmtree(Path(plan.partial) / DETERMINISTIC_FAILURES, ignore_errors=True)
            for _attempt in range(1 + scale.retries):
                executor.run()
                failed = executor.get_incomplete_ranks()
                # a shard that failed on its input fails again: no retry when every failure is one
                if not failed or len(deterministic_failures(plan.partial, failed)) == len(failed):
                    break
    finally:
        plan.release()  # the scenes / datasets that this process opened (workers == 1)
    on_input = deterministic_failures(plan.partial, failed)
    if failed and len(on_input) == len(failed):
        first = min(on_input)
        raise ShardsFailed(f"{plan.stage}: {len(failed)} of {tasks} shards failed on their input (not retried): "
                           f"task {first}, episodes {list(shard_episodes(plan.num_episodes, first, tasks))}: "
                           f"{on_input[first].strip()} (log {folder / 'logs' / f'task_{first:05d}.log'})")
    if failed:
        shards = "; ".join(f"task {r}: episodes {list(shard_episodes(plan.num_episodes, r, tasks))}: "
                           f"{task_error(folder / 'logs' / f'task_{r:05d}.log')} "
                           f"(log {folder / 'logs' / f'task_{r:05d}.log'})" for r in failed)
        raise ShardsFailed(f"{plan.stage}: {len(failed)} of {tasks} shards failed {1 + scale.retries} times: {shards}; "
                           f"finished shards are kept in {plan.partial}: --resume=true runs only the failed ones")


def task_error(log: Path) -> str:
    """The last error datatrove logged for a task (its exception's message), or a placeholder."""
    try:
        lines = [ln for ln in Path(log).read_text(errors="replace").splitlines() if "| ERROR" in ln]
    except OSError:
        return "(no log)"
    return lines[-1].split(" - ", 1)[-1].strip() if lines else "(no error logged)"


@contextmanager
def _recorded_sbatch(submissions: list[dict], submit: bool):
    """Record every script datatrove hands to sbatch; when ``submit`` is false, do not call sbatch.

    A dry run answers each submission with a placeholder job id ``@JOBn@``, so that the
    dependencies datatrove derives from it stay visible (and are filled in by submit.sh).
    """
    import datatrove.executor.slurm as slurm

    launch = slurm.launch_slurm_job

    def record(contents: str, job_id_retriever, *args) -> str:
        job_id = launch(contents, job_id_retriever, *args) if submit else f"@JOB{len(submissions) + 1}@"
        submissions.append({"script": contents, "sbatch_args": list(args), "job_id": str(job_id)})
        return job_id

    slurm.launch_slurm_job = record
    try:
        yield
    finally:
        slurm.launch_slurm_job = launch


def slurm_executors(plan, scale: ScaleConfig, root: Path):
    """(shards, finish) SlurmPipelineExecutors; ``finish`` depends on ``shards`` (afterok)."""
    from datatrove.executor.slurm import SlurmPipelineExecutor

    tasks = num_tasks(scale, plan.num_episodes)
    job_name = scale.job_name or f"lpl_{plan.stage}"
    env_command = scale.env_command or f"source {shlex.quote(str(Path(sys.prefix) / 'bin' / 'activate'))}"
    common = dict(
        time=scale.time, partition=scale.partition, cpus_per_task=scale.cpus_per_task,
        mem_per_cpu_gb=scale.mem_per_cpu_gb, qos=scale.qos or "", env_command=env_command, requeue=scale.requeue,
        sbatch_args={"account": scale.account} if scale.account else None,
    )
    shards = SlurmPipelineExecutor(
        pipeline=[EpisodeShard(plan)], tasks=tasks, workers=scale.max_concurrent, job_name=job_name,
        logging_dir=str(root / f"shards_{tasks}tasks"), **common,
    )
    finish = SlurmPipelineExecutor(
        pipeline=[FinishDataset(plan, root / "result.json")], tasks=1, job_name=f"{job_name}_finish",
        logging_dir=str(root / "finish"), depends=shards, **common,
    )
    return shards, finish


def submit_slurm(plan, scale: ScaleConfig, root: Path) -> dict:
    """Submit (or, dry run, only write) the shards' array and the job that finishes the dataset."""
    shards, finish = slurm_executors(plan, scale, root)
    forget_stale_completions(Path(shards.logging_dir.path), plan, shards.tasks)
    submissions: list[dict] = []
    with _recorded_sbatch(submissions, submit=not scale.dry_run):
        finish.run()  # launches its dependency (the shards' array) first
    if scale.dry_run:
        logger.warning("dry run: nothing was submitted (datatrove's 'launched' lines above name placeholder ids)")
    out_dir = root / ("dry_run" if scale.dry_run else "submitted")
    out_dir.mkdir(parents=True, exist_ok=True)
    for i, s in enumerate(submissions, 1):
        path = out_dir / f"sbatch_{i:02d}.slurm"
        path.write_text(s["script"])
        s["path"] = str(path)
    result = {
        "executor": "slurm", "submitted": not scale.dry_run, "stage": plan.stage, "output_root": str(plan.out),
        "episodes": plan.num_episodes, "tasks": shards.tasks, "logging_dir": str(root),
        "shards_job_id": shards.job_id, "finish_job_id": finish.job_id,
        "result_file": str(root / "result.json"),
        "sbatch": [{"path": s["path"], "sbatch_args": s["sbatch_args"], "job_id": s["job_id"]} for s in submissions],
    }
    if scale.dry_run:
        result["submit_script"] = str(write_submit_script(out_dir / "submit.sh", submissions))
    (out_dir / "submissions.json").write_text(json.dumps(result, indent=1))
    return result


def write_submit_script(path: Path, submissions: list[dict]) -> Path:
    """A bash script that submits the recorded scripts in order, filling in the job ids."""
    lines = ["#!/bin/bash", "# Written by lerobot-precise-labels (--scale.dry_run=true): submits what a run without",
             "# the dry run would have submitted, in the same order and with the same dependencies.",
             "set -euo pipefail",
             "# from where the command ran: the jobs start there (relative paths in the plan stay valid)",
             f"cd {shlex.quote(os.getcwd())}"]
    for i, s in enumerate(submissions, 1):
        placeholders = [f"@JOB{k}@" for k in range(1, i)]
        args = list(s["sbatch_args"])
        for k, ph in enumerate(placeholders, 1):
            args = [a.replace(ph, f"${{JOB{k}}}") for a in args]
        argv = " ".join(f'"{a}"' for a in args)
        used = [k for k, ph in enumerate(placeholders, 1) if ph in s["script"]]
        script = shlex.quote(s["path"])
        if used:
            subst = " ".join(f'-e "s/@JOB{k}@/${{JOB{k}}}/g"' for k in used)
            lines.append(f"JOB{i}=$(sed {subst} {script} | sbatch --parsable {argv} | cut -d';' -f1)")
        else:
            lines.append(f"JOB{i}=$(sbatch --parsable {argv} {script} | cut -d';' -f1)")
        lines.append(f'echo "submitted {script}: job $JOB{i}"')
    path.write_text("\n".join(lines) + "\n")
    path.chmod(0o755)
    return path
