"""Modules imported when first used, not when their importer is: the commands' configs (read by
``--help`` and by the input checks) import the modules that hold numba kernels and scipy
without paying their seconds of import."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType


def lazy_module(name: str) -> ModuleType:
    """``name`` as a module whose code runs at its first attribute access (``importlib.util.LazyLoader``);
    the module itself if it is already imported. ``name``'s parent package is imported now."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ModuleNotFoundError(f"no module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
