"""Worker processes that never outlive the command that started them.

A spawned worker whose parent is killed (SIGKILL leaves no chance to clean up) would otherwise
keep its simulator, GL context and datasets, hundreds of megabytes, blocked on a queue no one
feeds. Linux's ``PR_SET_PDEATHSIG`` has the kernel send the worker SIGKILL when its parent dies.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> bool:
    """In a worker process: ask the kernel to kill this process when its parent dies. Returns
    whether it could (Linux only; elsewhere a no-op). A parent already gone kills it at once."""
    if not sys.platform.startswith("linux") or multiprocessing.parent_process() is None:
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        return False
    parent = multiprocessing.parent_process()
    if parent is not None and parent.pid != os.getppid():  # it died before the request was in place
        os.kill(os.getpid(), signal.SIGKILL)
    return True
