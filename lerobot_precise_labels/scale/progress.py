"""Frame progress across worker processes, for the one bar a command shows.

The workers are separate processes (datatrove's spawned local workers, or Slurm jobs). A worker
writes how many frames of its current episode it has done into a small file under
``<output_root>.partial/progress/``; ``EpisodePlan.frames_done`` adds those counts to the frames
of the finished episodes, for the bar that ``executors._frame_progress`` draws. Without it the
bar moved only when an episode finished: a two-episode quickstart sat at 0 of 238 frames for 93 s
of its 97 s.

A plan's ``process`` wraps an episode in :func:`episode_progress`, and the frame loop iterates
through :func:`counted`; outside an :func:`episode_progress` (tests, the Python API) ``counted``
just yields.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")

# a count is written at most this often (and once at the end): ~0.1 ms a write, invisible
WRITE_INTERVAL_S = 0.25

_current: Path | None = None


def progress_file(partial: Path, episode: int) -> Path:
    return Path(partial) / "progress" / f"episode_{episode:06d}.frames"


@contextmanager
def episode_progress(path: Path):
    """Frames iterated through :func:`counted` inside this block are counted into ``path``."""
    global _current
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    previous, _current = _current, path
    try:
        yield
    finally:
        _current = previous


def _write(path: Path, count: int) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(str(count))
    os.replace(tmp, path)  # a reader never sees a half-written count


def counted(frames: Iterable[T]) -> Iterator[T]:
    """Yields ``frames``; inside :func:`episode_progress`, records how many have been done."""
    path = _current
    if path is None:
        yield from frames
        return
    done, last = 0, time.monotonic()
    _write(path, 0)
    for frame in frames:
        yield frame
        done += 1
        if time.monotonic() - last >= WRITE_INTERVAL_S:
            _write(path, done)
            last = time.monotonic()
    _write(path, done)


def frames_done(path: Path) -> int:
    """The count a worker last wrote (0 when it has not started)."""
    try:
        return int(Path(path).read_text())
    except (OSError, ValueError):
        return 0
