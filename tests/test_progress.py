"""The one progress bar counts frames while an episode is under way (scale/progress.py): the
worker that converts or labels an episode reports its frames, not only finished episodes."""

from __future__ import annotations

from lerobot_precise_labels.scale import progress
from lerobot_precise_labels.scale.progress import counted, episode_progress, frames_done, progress_file


def test_counted_reports_frames_done_inside_an_episode(tmp_path, monkeypatch):
    assert list(counted(range(3))) == [0, 1, 2]  # outside an episode: a plain pass-through
    path = tmp_path / "progress" / "episode_000002.frames"
    assert frames_done(path) == 0  # not started
    monkeypatch.setattr(progress, "WRITE_INTERVAL_S", 0.0)
    with episode_progress(path):
        frames = counted(range(5))
        assert next(frames) == 0 and frames_done(path) == 0
        next(frames), next(frames)
        assert frames_done(path) == 2  # the third frame is being worked on
        assert list(frames) == [3, 4]
    assert frames_done(path) == 5
    assert list(counted(range(2))) == [0, 1] and frames_done(path) == 5  # the block is closed
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]  # no temporary files left


def test_convert_and_label_workers_count_their_frames(lift_td_hd, tmp_path):
    from lerobot_precise_labels.conversion.convert import ConvertConfig, plan_conversion
    from lerobot_precise_labels.labelling.transform import LabelConfig, plan_labelling

    label = plan_labelling(LabelConfig(input_root=lift_td_hd["hd"], output_root=tmp_path / "labelled"))
    assert label.process([1]) == [1]
    assert frames_done(progress_file(label.partial, 1)) == label.episode_frames(1) == 30
    assert not progress_file(label.partial, 0).exists()
    # what the bar shows: episode 1 finished, episode 0 half done by a worker
    progress_file(label.partial, 0).write_text("12")
    assert label.frames_done() == 30 + 12 and label.total_frames() == 3 * 30

    source = lift_td_hd["hd"].parent / "lift_iiwa.hdf5"
    conversion = plan_conversion(ConvertConfig(input=source, output_root=tmp_path / "converted", repo_id="local/c",
                                               role="hd", reconstruction_views=False, policy_views=False))
    try:
        assert conversion.process([0]) == [0]
    finally:
        conversion.release()
    assert frames_done(progress_file(conversion.partial, 0)) == conversion.episode_frames(0) == 30
