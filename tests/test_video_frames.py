"""The labeller's episode reader (labelling/video_frames.py) on a real converted dataset: it
returns exactly what LeRobot's item read returns, and a frame the video lacks is a clear error."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_precise_labels.labelling.episode import dataset_camera_frames
from lerobot_precise_labels.labelling.video_frames import (
    EpisodeFrameError,
    decode_episode_frames,
    episode_video,
)


@pytest.fixture(scope="module")
def hd(lift_td_hd):
    return LeRobotDataset("local/lift_hd", root=lift_td_hd["hd"], depth_output_unit="m")


def _same(a, b):
    assert len(a) == len(b)
    for views_a, views_b in zip(a, b, strict=True):
        for va, vb in zip(views_a, views_b, strict=True):
            assert va.rgb.dtype == vb.rgb.dtype == np.uint8
            np.testing.assert_array_equal(va.rgb, vb.rgb)
            np.testing.assert_array_equal(va.depth_m, vb.depth_m)


def test_sequential_read_equals_lerobot_item_read(hd):
    assert hd.meta.total_episodes == 3
    for episode in (1, 2):  # episodes that start inside an aggregated file, after a join
        n = hd.meta.episodes[episode]["length"]
        sequential = list(dataset_camera_frames(hd, episode))
        # a decreasing request takes the item path (LeRobotDataset.__getitem__)
        items = list(dataset_camera_frames(hd, episode, range(n - 1, -1, -1)))[::-1]
        assert len(sequential) == n
        _same(sequential, items)
        assert 0.1 < float(np.median(sequential[0][0].depth_m)) < 3.0  # metres, not codes or mm
    # a sparse, ordered request returns those frames only
    sparse = list(dataset_camera_frames(hd, 2, [0, 3, 3, 17]))
    full = list(dataset_camera_frames(hd, 2))
    _same(sparse, [full[0], full[3], full[3], full[17]])


def test_missing_frame_names_file_episode_and_frame(hd):
    key = "observation.depth.rig_front_left"
    video = episode_video(hd, 2, key)
    assert video.is_depth and video.num_frames == hd.meta.episodes[2]["length"]
    longer = replace(video, num_frames=video.num_frames + 5)  # as if the file were truncated
    with pytest.raises(EpisodeFrameError, match=rf"episode 2 frame {video.num_frames + 2} .*not in the decoded"):
        list(decode_episode_frames(longer, [0, video.num_frames + 2], hd.tolerance_s))
    with pytest.raises(EpisodeFrameError, match="frame 99 does not exist"):
        list(decode_episode_frames(video, [99], hd.tolerance_s))
    frames = list(decode_episode_frames(video, range(video.num_frames), hd.tolerance_s))
    assert len(frames) == video.num_frames and frames[0].dtype == np.uint16 and frames[0].ndim == 2


def test_a_video_damaged_mid_file_names_the_file_and_episode(lift_td_hd, tmp_path):
    """Bytes overwritten in the middle of a video: FFmpeg's own error names neither the file nor
    the frame; the read says which file and episode, and what to do."""
    import os
    import shutil

    root = tmp_path / "hd"
    shutil.copytree(lift_td_hd["hd"], root)
    ds = LeRobotDataset("local/lift_hd", root=root, depth_output_unit="m")
    video = episode_video(ds, 1, "observation.images.rig_front_left")
    data = bytearray(video.path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 4000] = np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8).tobytes()
    video.path.write_bytes(bytes(data))
    assert os.path.getsize(video.path) == len(data)
    with pytest.raises(EpisodeFrameError, match=rf"{video.path}: episode \d: the video is damaged"):
        for e in range(ds.meta.total_episodes):
            list(decode_episode_frames(episode_video(ds, e, video.key), range(ds.meta.episodes[e]["length"]),
                                       ds.tolerance_s))
