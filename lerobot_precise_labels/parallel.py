"""Run one job per episode, in worker processes or in this one, with a progress bar.

Used by `convert` and `label`: both write each finished episode to disk themselves, so the
order in which jobs finish does not matter and an interrupted run resumes from what exists.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Sequence

from tqdm import tqdm


def run_episode_jobs(fn: Callable, todo: Sequence, *, total: int, desc: str, workers: int,
                     show_progress: bool = True, cleanup: Callable[[], None] | None = None) -> None:
    """Call ``fn(job)`` for every job; ``total`` counts the episodes already done too."""
    bar = tqdm(total=total, initial=total - len(todo), desc=desc, unit="ep", disable=not show_progress)
    try:
        if workers > 1 and len(todo) > 1:
            # spawn, not fork: each worker builds its own simulator / GL context / Open3D state
            with mp.get_context("spawn").Pool(min(workers, len(todo))) as pool:
                for _ in pool.imap_unordered(fn, todo):
                    bar.update(1)
        else:
            for job in todo:
                fn(job)
                bar.update(1)
    finally:
        bar.close()
        if cleanup is not None:
            cleanup()
