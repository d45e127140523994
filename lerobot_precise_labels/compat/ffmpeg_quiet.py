"""LeRobot 0.6.1 hands FFmpeg's logging back to FFmpeg's own printer after each video it
reads or writes (``av.logging.restore_default_callback()`` in ``datasets/video_utils.py``),
whose threshold is libav's default, INFO: every encoded video then prints its ``[libx264 @
...]`` statistics and every muxed one ``[mp4 @ ...] Starting second pass``. Raising libav's
own threshold (``av.logging.set_libav_level``) to ERROR silences them in that printer too,
whatever callback LeRobot installs; errors still print. Checked with PyAV 15.1.0.
``LEROBOT_PRECISE_LABELS_VERBOSE=1`` (``--verbose=true``) leaves FFmpeg's level alone.
"""

from __future__ import annotations

from lerobot_precise_labels.compat.robosuite_quiet import verbose

CHECKED_AV_VERSIONS = ("15.1.0",)


def install() -> None:
    if verbose():
        return
    import av.logging

    av.logging.set_libav_level(av.logging.ERROR)
