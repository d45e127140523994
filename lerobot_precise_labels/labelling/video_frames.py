"""Read one episode's frames of a LeRobot video feature in one sequential decode.

Why not ``dataset[i]``: LeRobot 0.6.1 decodes each item with its own seek, and for depth it
must use PyAV, whose seek lands on the keyframe *before* the requested time. In an aggregated
file two separately encoded episodes meet, and decoding across that join drops the new
episode's first frame: on a 50-episode square HD conversion (lossless HEVC depth, g=2),
``decode_video_frames(path, [220.2], 1e-4, "pyav")`` returned 220.15 s and 220.25 s but not
220.2 s, the first frame of episode 13, and the item read failed. Here every episode is
decoded from its own first frame (the first keyframe of its own encoded segment), forward, once
per video, and every wanted frame is checked to be there. It is also the fast path: one decode per
video instead of one seek per frame per camera (benchmarks/labeling.py reports frames/s).

The values equal LeRobot's item read: RGB as ``rgb24`` (checked equal to torchcodec's frames on
h264 yuv444p), depth as the 12-bit codes that :func:`lerobot.datasets.depth_utils.dequantize_depth`
turns into metres with the feature's own quantisation parameters.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# frames a decoder may hold back and emit late (B-frame reordering): how far past the last wanted
# frame the decode goes on before a missing frame is reported
REORDER_SLACK_FRAMES = 16


class EpisodeFrameError(ValueError):
    """A frame of an episode that the video does not yield; the message names file, episode and frame."""


@dataclass(frozen=True)
class EpisodeVideo:
    """Where one episode's frames of one video feature lie."""

    key: str
    path: Path
    episode_index: int
    from_timestamp_s: float
    num_frames: int
    fps: float
    is_depth: bool


def episode_video(dataset, episode_index: int, key: str) -> EpisodeVideo:
    """The segment of ``key``'s video file that holds ``episode_index`` (a ``LeRobotDataset``)."""
    meta = dataset.meta
    ep = meta.episodes[episode_index]
    return EpisodeVideo(key=key, path=Path(dataset.root) / meta.get_video_file_path(episode_index, key),
                        episode_index=episode_index,
                        from_timestamp_s=float(ep[f"videos/{key}/from_timestamp"]),
                        num_frames=int(ep["dataset_to_index"]) - int(ep["dataset_from_index"]),
                        fps=float(meta.fps), is_depth=key in meta.depth_keys)


def decode_episode_frames(video: EpisodeVideo, frame_indices: Iterable[int], tolerance_s: float) -> Iterator[np.ndarray]:
    """Yield the wanted frames (indices within the episode, non-decreasing) in that order:
    ``(H, W, 3)`` uint8 RGB or ``(H, W)`` uint16 12-bit depth codes."""
    import av

    wanted = [int(i) for i in frame_indices]
    if not wanted:
        return
    if any(b < a for a, b in zip(wanted, wanted[1:], strict=False)):
        raise ValueError("frame indices must be non-decreasing")
    bad = [i for i in wanted if not 0 <= i < video.num_frames]
    if bad:
        raise EpisodeFrameError(f"{video.path}: episode {video.episode_index} has {video.num_frames} frames; "
                                f"frame {bad[0]} does not exist")
    needed, last = set(wanted), wanted[-1]
    pending: dict[int, np.ndarray] = {}
    fmt = "gray12le" if video.is_depth else "rgb24"
    try:
        yield from _decode(av, video, wanted, needed, last, pending, fmt, tolerance_s)
    except av.FFmpegError as e:  # a damaged file: FFmpeg's message names neither file nor frame
        raise EpisodeFrameError(f"{video.path}: episode {video.episode_index}: the video is damaged and cannot be "
                                f"decoded ({e}); re-convert or re-record this episode") from e


def _decode(av, video: EpisodeVideo, wanted: list[int], needed: set[int], last: int, pending: dict, fmt: str,
            tolerance_s: float) -> Iterator[np.ndarray]:
    k = 0  # position in `wanted`
    with av.open(str(video.path)) as container:
        stream = container.streams.video[0]
        # the episode's own first keyframe: the last keyframe at or before its first frame's time
        container.seek(round((video.from_timestamp_s + tolerance_s) / stream.time_base), backward=True,
                       any_frame=False, stream=stream)
        for frame in container.decode(stream):
            if frame.pts is None:
                continue
            position = (float(frame.pts * stream.time_base) - video.from_timestamp_s) * video.fps
            i = round(position)
            if abs(position - i) * 1.0 / video.fps > tolerance_s or i < 0:
                continue  # not one of this episode's frame times (an earlier episode's, or off-grid)
            if i in needed and i not in pending:
                pending[i] = frame.to_ndarray(format=fmt)
            while k < len(wanted) and wanted[k] in pending:
                out = pending[wanted[k]]
                k += 1
                if k == len(wanted) or wanted[k] != wanted[k - 1]:
                    pending.pop(wanted[k - 1])
                yield out
            if k == len(wanted) or i > last + REORDER_SLACK_FRAMES:
                break
    if k < len(wanted):
        i = wanted[k]
        raise EpisodeFrameError(
            f"{video.path}: episode {video.episode_index} frame {i} (t = {video.from_timestamp_s + i / video.fps:.4f} s "
            f"in the file) is not in the decoded video; the file is truncated or its timestamps are off the "
            f"{video.fps:g} fps grid"
        )
