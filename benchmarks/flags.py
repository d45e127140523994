"""The benchmarks' flags, parsed as the package's commands parse theirs (lerobot_precise_labels/cli.py).

Each benchmark declares its flags as one dataclass and calls :func:`parse`: draccus gives
``--key=value`` flags, ``--config_path=file.yaml`` (flags override the file), ``--help`` listing
every field with its default, booleans as ``--markdown=true``, and a one-line error naming the
script and the bad flag. List-valued flags stay comma-separated strings (``--tasks=lift,square``),
as before.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TypeVar

import draccus

from lerobot_precise_labels.cli import parsing_error_message

T = TypeVar("T")


def parse(config_class: type[T], argv: list[str] | None = None) -> T:
    """``config_class`` from ``argv`` (default ``sys.argv[1:]``); exits with ``<script>: error: ...``
    on a bad flag or a value that the config's own validation refuses."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        return draccus.parse(config_class=config_class, args=args)
    except draccus.utils.ParsingError as e:
        sys.exit(f"{Path(sys.argv[0]).name}: error: {parsing_error_message(e)}")
