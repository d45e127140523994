"""Damaged and wrong inputs end in one clear error naming the file, before any work, and
never in a library traceback or a reach for the Hub (docs/results/2026-12-23-input_faults.md)."""

from __future__ import annotations

import shutil

import pytest

from lerobot_precise_labels.labelling.episode import LabellingError
from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset
from lerobot_precise_labels.mixing.mix import MixConfig, MixError, mix


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_a_deleted_video_is_named_and_never_fetched(lift_td_hd, tmp_path, monkeypatch):
    monkeypatch.setenv("HF_ENDPOINT", "http://127.0.0.1:9")  # any request to a hub would fail loudly
    hd = _copy(lift_td_hd["hd"], tmp_path / "hd")
    (video,) = sorted((hd / "videos" / "observation.depth.rig_front_left").rglob("*.mp4"))
    video.unlink()
    with pytest.raises(LabellingError, match=rf"1 file\(s\) missing or empty: {video} \(episode 0, "
                                             r"observation.depth.rig_front_left\).*never completed from the Hub"):
        label_dataset(LabelConfig(input_root=hd, output_root=tmp_path / "out"), show_progress=False)
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()


def test_a_truncated_parquet_and_a_broken_info_json_are_named(lift_td_hd, tmp_path):
    td = _copy(lift_td_hd["td"], tmp_path / "td")
    (data,) = sorted((td / "data").rglob("*.parquet"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    with pytest.raises(MixError, match=rf"TD source {data}: not a readable parquet file"):
        mix(MixConfig(td_root=td, td_episodes=1, hd_root=None, hd_episodes=0, output_root=tmp_path / "m"),
            show_progress=False)
    hd = _copy(lift_td_hd["hd"], tmp_path / "hd")
    info = hd / "meta" / "info.json"
    info.write_text(info.read_text()[:-40])
    with pytest.raises(LabellingError, match=rf"{info}: not a valid LeRobot info.json \(JSONDecodeError"):
        label_dataset(LabelConfig(input_root=hd, output_root=tmp_path / "out"), show_progress=False)
