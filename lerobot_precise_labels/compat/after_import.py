"""Run a function on a module once it is imported (at once if it already is).

The console fixes patch names inside LeRobot and HF ``datasets``; importing those to patch them
costs seconds (torch, Arrow), which a command that refuses its input, or prints its help, must
not pay. :func:`when_imported` defers each patch to the import that needs it: a finder at the
front of ``sys.meta_path`` wraps the named module's loader so that the patch runs right after
the module's own code, before any importer sees it.
"""

from __future__ import annotations

import importlib.abc
import sys
import threading
from collections.abc import Callable
from types import ModuleType

_PENDING: dict[str, list[Callable[[ModuleType], None]]] = {}
_LOCK = threading.Lock()


class _PatchingLoader(importlib.abc.Loader):
    """The module's own loader, then the pending functions."""

    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        with _LOCK:
            pending = _PENDING.pop(module.__name__, [])
        for fn in pending:
            fn(module)

    def __getattr__(self, name):  # get_source, is_package, ...: the loader's own
        return getattr(self._loader, name)


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):
        if fullname not in _PENDING:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(fullname, path, target)
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _PatchingLoader(spec.loader)
                return spec
        return None


_FINDER = _Finder()


def when_imported(name: str, fn: Callable[[ModuleType], None]) -> None:
    """``fn(module)`` as soon as module ``name`` is imported; now if it already is."""
    module = sys.modules.get(name)
    if module is not None:
        fn(module)
        return
    with _LOCK:
        _PENDING.setdefault(name, []).append(fn)
    if _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)


def cancel(name: str) -> None:
    """Drop the functions still waiting for ``name``."""
    with _LOCK:
        _PENDING.pop(name, None)
