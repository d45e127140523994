"""Two sources of encoder chatter on the console.

LeRobot 0.6.1 hands FFmpeg's logging back to FFmpeg's own printer after each video it
reads or writes (``av.logging.restore_default_callback()`` in ``datasets/video_utils.py``),
whose threshold is libav's default, INFO: every encoded video then prints its ``[libx264 @
...]`` statistics and every muxed one ``[mp4 @ ...] Starting second pass``. Raising libav's
own threshold (``av.logging.set_libav_level``) to ERROR silences them in that printer too,
whatever callback LeRobot installs; errors still print. Checked with PyAV 15.1.0.

x265 (the depth videos' HEVC encoder) prints its own ``x265 [info]: ...`` banner and
``encoded N frames`` statistics to stderr, outside FFmpeg's logging; its ``log-level`` option
(added to the ``x265-params`` LeRobot passes, which does not change the bitstream) silences
them. ``LEROBOT_PRECISE_LABELS_VERBOSE=1`` (``--verbose=true``) leaves both alone.
"""

from __future__ import annotations

from lerobot_precise_labels.compat import verbose

CHECKED_AV_VERSIONS = ("15.1.0",)


def install() -> None:
    if verbose():
        return
    import av.logging

    av.logging.set_libav_level(av.logging.ERROR)


def quiet_x265_options(extra_options: dict) -> dict:
    """``extra_options`` of a LeRobot video encoder config with x265's console output at errors."""
    if verbose():
        return dict(extra_options)
    params = [p for p in str(extra_options.get("x265-params", "")).split(":") if p and not p.startswith("log-level=")]
    return {**extra_options, "x265-params": ":".join([*params, "log-level=error"])}
