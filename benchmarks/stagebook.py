"""Which stage of a long benchmark ran, is running, or is left, and how long each took.

A benchmark that fills over many interrupted invocations (data, labels, each training, each
evaluation block) records every stage it starts in one JSON file beside its outputs,
``<workdir>/stages.json``: the process that runs it, when it started, and, once it ends, the
seconds it ran (summed over the invocations that resumed it). Several invocations may share one
workdir (one trains TD while another labels HD), so every read-modify-write of the file holds an
exclusive ``flock`` on ``stages.json.lock``. A stage whose recorded process is gone and that did
not finish was interrupted: the next invocation resumes it.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

DONE, RUNNING, INTERRUPTED, FAILED, LEFT = "done", "running", "interrupted", "failed", "left"


def pid_alive(pid: int | None) -> bool:
    """Whether process ``pid`` exists (a zombie counts as gone)."""
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie is dead for our purposes: it will never finish the stage
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


@dataclass(frozen=True)
class StageRecord:
    name: str
    state: str  # one of DONE, RUNNING, INTERRUPTED, FAILED, LEFT
    seconds: float  # summed over every invocation that ran it (a running one: so far)
    runs: int  # invocations that started it
    started: float | None  # unix time of the latest start
    pid: int | None
    error: str | None = None


class StageBook:
    """``stages.json`` of one workdir: start, finish and read stages (safe across processes)."""

    def __init__(self, workdir: Path):
        self.path = Path(workdir) / "stages.json"

    @contextmanager
    def _locked(self) -> Iterator[dict]:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path.with_name(self.path.name + ".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                data = json.loads(self.path.read_text()) if self.path.exists() else {}
                yield data
                tmp = self.path.with_name(self.path.name + f".tmp{os.getpid()}")
                tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
                os.replace(tmp, self.path)  # a reader never sees half a file
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def _start(self, name: str) -> float:
        now = time.time()
        with self._locked() as data:
            entry = data.setdefault(name, {"seconds": 0.0, "runs": 0})
            entry.update(state=RUNNING, pid=os.getpid(), started=now, runs=entry.get("runs", 0) + 1)
            entry.pop("error", None)
        return now

    def _end(self, name: str, started: float, state: str, error: str | None = None) -> None:
        with self._locked() as data:
            entry = data.setdefault(name, {"seconds": 0.0, "runs": 1})
            entry["seconds"] = round(entry.get("seconds", 0.0) + time.time() - started, 1)
            entry.update(state=state, pid=None, finished=time.time())
            if error:
                entry["error"] = error[:500]

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Record ``name`` as running for the ``with`` block: done when it returns, failed when it
        raises (the error kept), interrupted when the process is killed (seen by the next reader)."""
        started = self._start(name)
        try:
            yield
        except BaseException as e:
            self._end(name, started, FAILED if isinstance(e, Exception | SystemExit) else INTERRUPTED, str(e))
            raise
        self._end(name, started, DONE)

    def mark_done(self, name: str) -> None:
        """``name``'s output was found complete without a record (made before records existed)."""
        with self._locked() as data:
            if data.get(name, {}).get("state") != DONE:
                data.setdefault(name, {"seconds": 0.0, "runs": 0}).update(state=DONE, pid=None)

    def read(self) -> dict[str, StageRecord]:
        data = json.loads(self.path.read_text()) if self.path.exists() else {}
        out = {}
        for name, e in data.items():
            state = e.get("state", LEFT)
            seconds = float(e.get("seconds", 0.0))
            if state == RUNNING:
                if pid_alive(e.get("pid")):
                    seconds += time.time() - float(e.get("started") or time.time())
                else:
                    state = INTERRUPTED
            out[name] = StageRecord(name, state, round(seconds, 1), int(e.get("runs", 0)), e.get("started"),
                                    e.get("pid"), e.get("error"))
        return out

