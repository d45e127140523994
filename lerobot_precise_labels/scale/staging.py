"""Staged outputs: how ``convert``, ``label`` and ``mix`` write a dataset so nothing is half-written.

Every command builds its dataset under ``<output_root>.partial/`` and renames the finished
dataset into place as its last step. A resumable command (convert, label) also keeps a
``job.json`` there, the record of what it was started with: ``--resume=true`` continues only a
run whose record is the same, and a run id (``scale.config.attempt_id``) that names its
executor logs.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from lerobot_precise_labels.scale.config import attempt_id

JOB_FILE = "job.json"


def partial_dir(out: Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".partial")


def refuse_existing(out: Path) -> None:
    if Path(out).exists():
        raise FileExistsError(f"{out} exists; choose another --output_root or remove it")


def open_stage(out: Path, job_record: dict, resume: bool, *, what: str, subdirs: tuple[str, ...] = (),
               mismatch: str = "a different input or configuration") -> tuple[Path, str]:
    """``(<out>.partial, run id)`` for a resumable run; refuses an existing output, an interrupted
    run without ``--resume=true``, and a resume whose ``job.json`` differs from ``job_record``.

    ``what`` names the run in the refusal ("conversion", "labelling run"); ``subdirs`` are created
    with a new stage.
    """
    refuse_existing(out)
    partial = partial_dir(out)
    record = json.loads(json.dumps(job_record, default=str))
    if partial.exists() and not resume:
        raise FileExistsError(f"{partial} holds an interrupted {what}; pass --resume=true or delete it")
    if partial.exists():
        job = partial / JOB_FILE
        previous = json.loads(job.read_text()) if job.exists() else None
        if previous != record:
            raise ValueError(f"cannot resume {partial}: it was started with {mismatch}")
    else:
        partial.mkdir(parents=True)
        for sub in subdirs:
            (partial / sub).mkdir(parents=True)
        (partial / JOB_FILE).write_text(json.dumps(record, indent=1))
    return partial, attempt_id(partial)


def fresh_stage(out: Path) -> Path:
    """``<out>.partial`` emptied, for a run that is not resumable (mix)."""
    refuse_existing(out)
    partial = partial_dir(out)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    return partial


def publish(built: Path, out: Path, partial: Path) -> None:
    """Move the finished dataset ``built`` (inside ``partial``) to ``out`` and drop the stage."""
    refuse_existing(out)
    os.replace(built, out)
    shutil.rmtree(partial)
