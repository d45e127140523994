"""Progress bars of LeRobot 0.6.1 and HF ``datasets`` 4.x inside our commands.

What goes wrong: every episode a command saves runs ``datasets.Dataset.map`` in LeRobot's
``embed_images`` (``lerobot/datasets/io_utils.py``), which draws a "Map: 100%|..." bar, and
``mix`` (LeRobot's ``aggregate_datasets``) and the dataset tools draw "Validate all meta data",
"Copy data and videos" and "Processing data files" bars. A 50-episode ``convert`` printed 50
"Map" bars around its one frame-counting bar.

The fix: HF ``datasets``' own switch (``datasets.disable_progress_bars()``, public API), and
LeRobot's bars constructed with ``disable=True`` by replacing the ``tqdm`` names that its
``aggregate`` (the module) and ``dataset_tools`` (the class) modules imported. Our own bars
(tqdm imported by our modules) are untouched. ``--verbose=true`` keeps them all.

A second hole: LeRobot's ``SuppressProgressBars`` (``utils/utils.py``), around every parquet
load in ``io_utils.load_nested_dataset``, *enables* HF ``datasets``' bars on exit whatever they
were before, so the first dataset a process reads turned the "Map" bars back on (a benchmark
that converts, reads, then converts again printed them). ``io_utils``' name is replaced by a
context that restores the previous state.
"""

from __future__ import annotations

import functools

from lerobot_precise_labels.compat import verbose
from lerobot_precise_labels.compat.after_import import cancel, when_imported

CHECKED_LEROBOT_VERSIONS = ("0.6.1",)
# module -> how it imported tqdm ("module": ``import tqdm``; "class": ``from tqdm import tqdm``)
HOOKED_MODULES = {"lerobot.datasets.aggregate": "module", "lerobot.datasets.dataset_tools": "class"}
SUPPRESS_MODULE = "lerobot.datasets.io_utils"  # imported SuppressProgressBars by name
_ORIGINAL: dict = {}


class RestoringSuppressProgressBars:
    """LeRobot's ``SuppressProgressBars``, but leaving HF datasets' bars as it found them."""

    def __enter__(self):
        import datasets

        self._enabled = datasets.is_progress_bar_enabled()
        datasets.disable_progress_bars()
        return self

    def __exit__(self, exc_type, exc_val, exc_tb):
        import datasets

        if self._enabled:
            datasets.enable_progress_bars()


class _QuietTqdmModule:
    """Stands in for the ``tqdm`` module in a module that calls ``tqdm.tqdm(...)``."""

    def __init__(self, module):
        self._module = module
        self.tqdm = functools.partial(module.tqdm, disable=True)

    def __getattr__(self, name):
        return getattr(self._module, name)


def _quiet_datasets(datasets) -> None:
    datasets.disable_progress_bars()
    _ORIGINAL["datasets"] = True


def _checked() -> bool:
    import lerobot

    return lerobot.__version__ in CHECKED_LEROBOT_VERSIONS


def _quiet_bars(module, kind: str) -> None:
    if not _checked():
        return  # unchecked internals: LeRobot's bars stay as they are
    original = module.tqdm
    _ORIGINAL[module.__name__] = original
    module.tqdm = _QuietTqdmModule(original) if kind == "module" else functools.partial(original, disable=True)


def _restoring_suppress(io_utils) -> None:
    if not _checked():
        return
    _ORIGINAL[SUPPRESS_MODULE] = io_utils.SuppressProgressBars
    io_utils.SuppressProgressBars = RestoringSuppressProgressBars


_INSTALLED: list[bool] = []


def install() -> None:
    """Silence the bars (idempotent; a no-op under ``--verbose=true`` or another LeRobot). Each
    patch runs when its module is imported (compat/after_import.py): installing costs nothing
    in a command that never reads a dataset."""
    if verbose() or _INSTALLED:
        return
    _INSTALLED.append(True)
    when_imported("datasets", _quiet_datasets)
    for name, kind in HOOKED_MODULES.items():
        when_imported(name, functools.partial(_quiet_bars, kind=kind))
    when_imported(SUPPRESS_MODULE, _restoring_suppress)


def uninstall() -> None:
    import importlib

    _INSTALLED.clear()
    for name in ("datasets", SUPPRESS_MODULE, *HOOKED_MODULES):
        cancel(name)
    if _ORIGINAL.pop("datasets", None):
        importlib.import_module("datasets").enable_progress_bars()
    if SUPPRESS_MODULE in _ORIGINAL:
        importlib.import_module(SUPPRESS_MODULE).SuppressProgressBars = _ORIGINAL.pop(SUPPRESS_MODULE)
    for name in list(_ORIGINAL):
        importlib.import_module(name).tqdm = _ORIGINAL.pop(name)
