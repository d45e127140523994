"""The benchmarks' flags, parsed as the package's commands parse theirs (lerobot_precise_labels/cli.py).

Each benchmark declares its flags as one dataclass and calls :func:`parse`: draccus gives
``--key=value`` flags, ``--config_path=file.yaml`` (flags override the file), ``--help`` listing
every field with its default, booleans as ``--markdown=true``, and a one-line error naming the
script and the bad flag. List-valued flags stay comma-separated strings (``--tasks=lift,square``),
as before. Like the commands, a benchmark's console shows its own output only: the LeRobot, HF
``datasets`` and FFmpeg chatter that ``compat/`` filters stays off unless
``LEROBOT_PRECISE_LABELS_VERBOSE=1``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TypeVar

import draccus

from lerobot_precise_labels.cli import parsing_error_message

T = TypeVar("T")


def parse(config_class: type[T], argv: list[str] | None = None, quiet: bool = True) -> T:
    """``config_class`` from ``argv`` (default ``sys.argv[1:]``); exits with ``<script>: error: ...``
    on a bad flag or a value that the config's own validation refuses. ``quiet=False`` leaves
    :func:`quiet_libraries` to the caller (it imports torch, so a benchmark that must set thread
    counts first calls it afterwards)."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        config = draccus.parse(config_class=config_class, args=args)
    except draccus.utils.ParsingError as e:
        sys.exit(f"{Path(sys.argv[0]).name}: error: {parsing_error_message(e)}")
    if quiet:
        quiet_libraries()
    return config


def quiet_libraries() -> None:
    """The console filters that every command installs (``cli._take_verbose``): no per-episode
    "Map" bars, no FFmpeg statistics."""
    from lerobot_precise_labels.compat import ffmpeg_quiet, lerobot_bars_quiet

    ffmpeg_quiet.install()
    lerobot_bars_quiet.install()
