"""robosuite 1.5.2 prints five warning lines on every import, about optional packages and a
private macro file this project does not use (``[robosuite WARNING] No private macro file
found!``, ``Could not import robosuite_models``, ``Could not load the mink-based whole-body
IK`` ...), plus a ``SyntaxWarning`` from its ASCII-art logo when ``__init__.py`` is compiled.
Every command of ours imports it at least once per process, so a quiet console needs them gone.

The fix is a filter on robosuite's logger (``robosuite_logs``, created by
``robosuite.utils.log_utils.DefaultLogger``), installed before robosuite is first imported,
that drops exactly these messages; every other robosuite warning still shows. Setting
``LEROBOT_PRECISE_LABELS_VERBOSE=1`` (what ``--verbose=true`` does) keeps them all.
"""

from __future__ import annotations

import logging
import warnings

from lerobot_precise_labels.compat import VERBOSE_ENV, verbose  # noqa: F401 (VERBOSE_ENV: tests use it)

CHECKED_ROBOSUITE_VERSIONS = ("1.5.2",)
LOGGER_NAME = "robosuite_logs"  # robosuite/utils/log_utils.py DefaultLogger's default name
IMPORT_TIME_MESSAGES = (
    "No private macro file found",
    "It is recommended to use a private macro file",
    "To setup, run:",
    "Could not import robosuite_models",
    "Could not load the mink-based whole-body IK",
)


class _DropImportChatter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return not any(m in message for m in IMPORT_TIME_MESSAGES)


FILTER = _DropImportChatter()


def install() -> None:
    """Drop robosuite's import-time chatter unless verbose; idempotent, call before importing it."""
    if verbose():
        return
    logger = logging.getLogger(LOGGER_NAME)
    if FILTER not in logger.filters:
        logger.addFilter(FILTER)
    warnings.filterwarnings("ignore", message=r"invalid escape sequence", category=SyntaxWarning,
                            module=r".*robosuite.*")  # compile-time warnings carry the file path
