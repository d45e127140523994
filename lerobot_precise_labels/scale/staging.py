"""Staged outputs: how ``convert``, ``label`` and ``mix`` write a dataset so nothing is half-written.

Every command builds its dataset under ``<output_root>.partial/`` and renames the finished
dataset into place as its last step. A resumable command (convert, label) also keeps a
``job.json`` there, the record of what it was started with: ``--resume=true`` continues only a
run whose record is the same, and a run id (``scale.config.attempt_id``) that names its
executor logs.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import shutil
import sys
import time
from pathlib import Path

from lerobot_precise_labels.scale.config import attempt_id

JOB_FILE = "job.json"


def partial_dir(out: Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".partial")


class OutputBusy(FileExistsError):
    """Another live process is writing this output root."""


_HELD: dict[str, int] = {}  # lock file -> open descriptor, for the outputs this process writes


def lock_path(out: Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".lock")


def hold_writer_lock(out: Path) -> None:
    """Make this process the one writer of ``out`` until :func:`release_writer_lock` (or its exit).

    An exclusive ``flock`` on ``<out>.lock``: the kernel drops it when the process dies, however it
    dies, so a crashed or killed run never blocks the next one, while a live one refuses a second
    run (which would otherwise label everything twice and race it to the final rename). The file
    names the holder for the message.
    """
    lock = lock_path(out)
    lock.parent.mkdir(parents=True, exist_ok=True)
    key = str(lock.resolve())
    if key in _HELD:
        return
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = json.loads(os.read(fd, 65536) or b"{}")
        except ValueError:
            holder = {}
        os.close(fd)
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(holder["started"])) if "started" in holder else "?"
        raise OutputBusy(f"{out} is being written by another run: process {holder.get('pid', '?')} "
                         f"({' '.join(holder.get('argv', []))[:200]}), since {since} (lock {lock}); wait for it to "
                         "end or stop it. A run whose process is gone holds no lock: then rerun with --resume=true") from None
    os.ftruncate(fd, 0)
    os.write(fd, json.dumps({"pid": os.getpid(), "started": time.time(), "argv": sys.argv}).encode())
    _HELD[key] = fd


def release_writer_lock(out: Path) -> None:
    lock = lock_path(out)
    fd = _HELD.pop(str(lock.resolve()), None)
    if fd is not None:
        lock.unlink(missing_ok=True)
        os.close(fd)


def releases_writer_lock(output_of):
    """Decorate a command ``fn(cfg, ...)``: whatever way it ends, the writer lock it took on
    ``output_of(cfg)`` is released (a failed run does not keep a resume in the same process, or
    a later command, waiting; a killed one holds nothing anyway)."""

    def wrap(fn):
        @functools.wraps(fn)
        def command(cfg, *args, **kwargs):
            try:
                return fn(cfg, *args, **kwargs)
            finally:
                release_writer_lock(output_of(cfg))

        return command

    return wrap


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
    hold_writer_lock(out)
    try:
        return _open_stage(out, job_record, resume, what, subdirs, mismatch)
    except BaseException:
        release_writer_lock(out)  # refused: the next run is not kept waiting on this one
        raise


def _open_stage(out: Path, job_record: dict, resume: bool, what: str, subdirs: tuple[str, ...],
                mismatch: str) -> tuple[Path, str]:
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
    hold_writer_lock(out)
    try:
        refuse_existing(out)
    except FileExistsError:
        release_writer_lock(out)
        raise
    partial = partial_dir(out)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    return partial


def publish(built: Path, out: Path, partial: Path) -> None:
    """Move the finished dataset ``built`` (inside ``partial``) to ``out`` and drop the stage."""
    refuse_existing(out)
    os.replace(built, out)
    shutil.rmtree(partial)
    release_writer_lock(out)
