"""Workarounds for behaviour of our dependencies, each in one module with the version it was
checked against and a test that fails when the hooked internals change (tests/test_compat.py).

- :mod:`.lerobot_column_query`: LeRobot 0.6.1 ``DatasetReader._query_hf_dataset`` spends most
  of a low-dim training step copying Arrow schemas; a column cache makes it ~20x faster.
- :mod:`.robosuite_quiet`: robosuite 1.5.2 prints five optional-package warnings and a
  SyntaxWarning on every import; a filter on its logger drops exactly those.
- :mod:`.datatrove_quiet`: datatrove 0.10.1 logs banners and INFO lines of every shard to the
  console; they go to the task logs only (warnings and errors still show).
- :mod:`.lerobot_bars_quiet`: LeRobot 0.6.1 and HF ``datasets`` draw a bar per saved episode
  ("Map") and per merge step ("Copy data and videos"); they are constructed disabled, and
  LeRobot's ``SuppressProgressBars``, which turned HF's bars back on after every parquet load,
  restores what it found.
- :mod:`.ffmpeg_quiet`: LeRobot 0.6.1 returns FFmpeg's logging to FFmpeg's INFO printer
  after each video; libav's threshold is raised to ERROR.

- :mod:`.robosuite_render`: robosuite 1.5.2's offscreen renderer does not bind its GL context
  before drawing, and a dropped context's ``free()`` can unbind ours mid-render; one render
  binds and pauses the garbage collector (and turns mirror reflections off).
- :mod:`.lerobot_remove_feature`: LeRobot 0.6.1's ``remove_feature`` keeps the removed
  features' per-episode statistics, which a later ``delete_episodes`` refuses; they are dropped.
- :mod:`.hf_card_validation`: huggingface_hub 1.33's ``RepoCard.validate`` posts to
  huggingface.co whatever ``HF_ENDPOINT`` says; behind another endpoint it is skipped for the
  push (the endpoint validates the card at commit).

The four console filters (all but the column cache) step aside when
``LEROBOT_PRECISE_LABELS_VERBOSE=1`` (``--verbose=true``).
"""

import os

VERBOSE_ENV = "LEROBOT_PRECISE_LABELS_VERBOSE"  # set by every subcommand's --verbose=true


def verbose() -> bool:
    """Whether the libraries' console logging should stay as they make it (no filtering)."""
    return os.environ.get(VERBOSE_ENV, "") not in ("", "0", "false", "False")
