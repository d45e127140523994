"""datatrove 0.10.1 prints its pipeline banner, "Launching pipeline for rank=..." and per-task
INFO lines to stderr for every shard (``add_task_logger`` gives local rank 0 an INFO sink on
stderr; ``setup_default_logger`` re-adds a DEBUG one after each task). A command of ours runs
one shard per episode, so a conversion printed hundreds of them around its progress bar.

The fix keeps every line in the task's log file (``<partial>/datatrove/.../logs/task_*.log``,
which error messages point to) and lets only warnings and errors reach the console: tasks
are logged as a non-zero local rank (datatrove's own "no console" setting, whose stderr sink
is ERROR; datatrove uses the local rank for nothing else), and the default sink is WARNING.
``LEROBOT_PRECISE_LABELS_VERBOSE=1`` (``--verbose=true``) keeps datatrove's behaviour.
"""

from __future__ import annotations

import sys

from lerobot_precise_labels.compat import verbose

CHECKED_DATATROVE_VERSIONS = ("0.10.1",)
_ORIGINAL: dict = {}


def install() -> None:
    """Quiet datatrove's console logging in this process (idempotent; see the module docstring)."""
    if verbose() or _ORIGINAL:
        return
    import datatrove.executor.base as base
    import datatrove.utils.logging as dt_logging

    _ORIGINAL["add_task_logger"] = base.add_task_logger
    _ORIGINAL["setup_default_logger"] = dt_logging.setup_default_logger

    def add_task_logger(logging_dir, rank: int, local_rank: int = 0, node_rank: int = -1):
        return _ORIGINAL["add_task_logger"](logging_dir, rank, max(1, local_rank), node_rank=node_rank)

    def setup_default_logger() -> None:
        dt_logging.logger.remove()
        dt_logging.logger.add(sys.stderr, level="WARNING", colorize=dt_logging.DATATROVE_COLORIZE_LOGS)

    base.add_task_logger = add_task_logger
    dt_logging.setup_default_logger = setup_default_logger
    setup_default_logger()
