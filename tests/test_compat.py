"""compat/: each workaround is checked against the internals it hooks and against the original."""

from __future__ import annotations

import inspect

import pytest
import torch


def test_column_query_hooks_the_lerobot_internals_it_was_written_for():
    import lerobot
    from lerobot.datasets import dataset_reader

    from lerobot_precise_labels.compat import lerobot_column_query as fix

    assert lerobot.__version__ in fix.CHECKED_LEROBOT_VERSIONS, (
        f"LeRobot {lerobot.__version__}: re-check compat/lerobot_column_query.py and add the version")
    original = fix._ORIGINAL.get("query", dataset_reader.DatasetReader._query_hf_dataset)
    source = inspect.getsource(original)
    assert fix.HOOKED_SOURCE_LINE in source, "DatasetReader._query_hf_dataset changed: re-check the fix"
    for attr in ("_absolute_to_relative_idx", "_meta", "hf_dataset"):
        assert attr in inspect.getsource(dataset_reader.DatasetReader), attr
    # what the fast get_item does again for a low-dim dataset: the row, the episode's bounds, the
    # clamped query indices with their padding, the task's name
    item_source = inspect.getsource(fix._ORIGINAL.get("get_item", dataset_reader.DatasetReader.get_item))
    for line in fix.HOOKED_ITEM_LINES:
        assert line in item_source, f"DatasetReader.get_item changed ({line!r}): re-check the fix"
    indices_source = inspect.getsource(dataset_reader.DatasetReader._get_query_indices)
    for line in fix.HOOKED_INDEX_LINES:
        assert line in indices_source, f"DatasetReader._get_query_indices changed ({line!r}): re-check the fix"


@pytest.mark.parametrize("episodes", [None, [1, 2]])
def test_column_query_returns_what_lerobot_returns(lift_td_hd, episodes):
    """Every item of a real low-dim mix, with delta timestamps across episode ends, is equal
    (values, dtypes, shapes, padding) with and without the fix."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.compat import lerobot_column_query as fix
    from lerobot_precise_labels.mixing.mix import MixConfig, mix

    root = lift_td_hd["hd"].parent / "compat_mix"
    if not root.exists():
        mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=3, hd_root=lift_td_hd["hd_labelled"], hd_episodes=3,
                      seed=0, output_root=root, repo_id="local/compat_mix", images=False))
    fps = 20
    dt = {"observation.state": [-1 / fps, 0], "action": [i / fps for i in range(-1, 15)]}

    def items(patched: bool):
        (fix.install if patched else fix.uninstall)()
        ds = LeRobotDataset("local/compat_mix", root=root, delta_timestamps=dt, episodes=episodes)
        out = [ds[i] for i in range(len(ds))]
        if patched:  # the fast get_item served these, not LeRobot's own
            assert fix._fast_item_possible(ds.reader, fix._columns(ds.reader))
        return out

    try:
        plain, fast = items(False), items(True)
    finally:
        fix.install()
    assert len(plain) == len(fast) > 0
    for a, b in zip(plain, fast, strict=False):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(a[k], torch.Tensor):
                assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
                assert torch.equal(a[k], b[k]), k
            else:
                assert a[k] == b[k], k
    assert any(bool(x["action_is_pad"].any()) for x in fast)  # episode ends were crossed


def test_robosuite_quiet_hooks_the_logger_it_was_written_for():
    import subprocess
    import sys

    import robosuite
    from robosuite.utils import log_utils

    from lerobot_precise_labels.compat import robosuite_quiet as fix

    assert robosuite.__version__ in fix.CHECKED_ROBOSUITE_VERSIONS, (
        f"robosuite {robosuite.__version__}: re-check compat/robosuite_quiet.py and add the version")
    default_name = inspect.signature(log_utils.DefaultLogger.__init__).parameters["logger_name"].default
    assert default_name == fix.LOGGER_NAME, "robosuite renamed its logger: re-check the filter"

    def stderr_of_import(env_extra: dict) -> str:
        import os

        env = {**os.environ, **env_extra}
        proc = subprocess.run([sys.executable, "-c", "import lerobot_precise_labels.sim.tasks"], capture_output=True,
                              text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr[-2000:]
        return proc.stderr

    loud = stderr_of_import({fix.VERBOSE_ENV: "1"})
    # the messages the filter exists for are still what robosuite prints (else the fix is dead code)
    assert sum(m in loud for m in fix.IMPORT_TIME_MESSAGES) >= 3, loud[-2000:]
    quiet = stderr_of_import({fix.VERBOSE_ENV: "0"})
    assert "robosuite WARNING" not in quiet and "SyntaxWarning" not in quiet, quiet[-2000:]


def test_datatrove_quiet_hooks_the_functions_it_was_written_for():
    from importlib.metadata import version

    import datatrove.executor.base as base
    import datatrove.utils.logging as dt_logging

    from lerobot_precise_labels.compat import datatrove_quiet as fix

    assert version("datatrove") in fix.CHECKED_DATATROVE_VERSIONS, "re-check compat/datatrove_quiet.py"
    original = fix._ORIGINAL.get("add_task_logger", dt_logging.add_task_logger)
    assert list(inspect.signature(original).parameters) == ["logging_dir", "rank", "local_rank", "node_rank"]
    source = inspect.getsource(original)
    assert '"INFO" if local_rank == 0 else "ERROR"' in source, "datatrove's console level rule changed"
    # the executor looks the function up in its own module at call time (what the hook replaces)
    assert "add_task_logger(self.logging_dir, rank, local_rank" in inspect.getsource(base.PipelineExecutor)
    # close_task_logger looks setup_default_logger up in its module (what the second hook replaces)
    assert "setup_default_logger()" in inspect.getsource(dt_logging.close_task_logger)


def test_ffmpeg_quiet_sets_the_level_lerobot_leaves_in_place():
    from importlib.metadata import version

    import av.logging
    from lerobot.datasets import video_utils

    from lerobot_precise_labels.compat import ffmpeg_quiet as fix

    assert version("av") in fix.CHECKED_AV_VERSIONS, "re-check compat/ffmpeg_quiet.py"
    assert "av.logging.restore_default_callback()" in inspect.getsource(video_utils), (
        "LeRobot no longer restores FFmpeg's printer: re-check whether the fix is still needed")
    assert hasattr(av.logging, "set_libav_level")


def test_lerobot_bars_quiet_hooks_the_names_lerobot_imported(monkeypatch):
    """The bars' modules still import tqdm the way the fix replaces it, and after install their
    bars (and HF datasets' "Map" bars) are constructed disabled while a bar of ours is not."""
    import importlib

    import datasets
    import lerobot
    import tqdm as tqdm_module

    from lerobot_precise_labels.compat import VERBOSE_ENV
    from lerobot_precise_labels.compat import lerobot_bars_quiet as fix

    assert lerobot.__version__ in fix.CHECKED_LEROBOT_VERSIONS, (
        f"LeRobot {lerobot.__version__}: re-check compat/lerobot_bars_quiet.py and add the version")
    monkeypatch.delenv(VERBOSE_ENV, raising=False)
    fix.uninstall()
    try:
        for name, kind in fix.HOOKED_MODULES.items():
            module = importlib.import_module(name)
            expected = tqdm_module if kind == "module" else tqdm_module.tqdm
            assert module.tqdm is expected, f"{name} no longer imports tqdm as a {kind}: re-check the fix"
            assert "tqdm" in inspect.getsource(module), name
        assert "Copy data and videos" in inspect.getsource(importlib.import_module("lerobot.datasets.aggregate"))
        fix.install()
        aggregate = importlib.import_module("lerobot.datasets.aggregate")
        tools = importlib.import_module("lerobot.datasets.dataset_tools")
        assert aggregate.tqdm.tqdm(range(3)).disable and tools.tqdm(range(3)).disable
        assert not datasets.utils.logging.is_progress_bar_enabled()
        assert not tqdm_module.tqdm(range(3), disable=False).disable
    finally:
        fix.install()


def test_reading_a_dataset_leaves_the_map_bars_off(monkeypatch, tmp_path):
    """LeRobot's SuppressProgressBars (around every parquet load) turns HF datasets' bars on as
    it exits; after install, reading a dataset leaves them as they were, on or off."""
    import importlib

    import datasets
    import pandas as pd

    from lerobot_precise_labels.compat import VERBOSE_ENV
    from lerobot_precise_labels.compat import lerobot_bars_quiet as fix

    io_utils = importlib.import_module(fix.SUPPRESS_MODULE)
    monkeypatch.delenv(VERBOSE_ENV, raising=False)
    fix.uninstall()
    assert "with SuppressProgressBars():" in inspect.getsource(io_utils.load_nested_dataset), (
        "LeRobot no longer wraps its parquet loads in SuppressProgressBars: re-check the fix")
    (tmp_path / "chunk-000").mkdir()
    pd.DataFrame({"episode_index": [0, 0], "x": [1.0, 2.0]}).to_parquet(tmp_path / "chunk-000" / "file-000.parquet")
    try:
        datasets.disable_progress_bars()
        io_utils.load_nested_dataset(tmp_path)
        assert datasets.is_progress_bar_enabled(), "LeRobot's context no longer re-enables the bars: drop the fix"
        fix.install()
        assert io_utils.SuppressProgressBars is fix.RestoringSuppressProgressBars
        assert len(io_utils.load_nested_dataset(tmp_path)) == 2
        assert not datasets.is_progress_bar_enabled()
        datasets.enable_progress_bars()
        with io_utils.SuppressProgressBars():
            assert not datasets.is_progress_bar_enabled()
        assert datasets.is_progress_bar_enabled()  # as it was
    finally:
        fix.install()
        datasets.disable_progress_bars()


def test_lerobot_bars_stay_under_verbose(monkeypatch):
    import datasets

    from lerobot_precise_labels.compat import VERBOSE_ENV
    from lerobot_precise_labels.compat import lerobot_bars_quiet as fix

    fix.uninstall()
    monkeypatch.setenv(VERBOSE_ENV, "1")
    try:
        fix.install()
        assert datasets.utils.logging.is_progress_bar_enabled()
        assert not fix._ORIGINAL
    finally:
        monkeypatch.delenv(VERBOSE_ENV)
        fix.install()


def test_robosuite_render_hooks_the_internals_it_was_written_for():
    import robosuite
    from robosuite.utils import binding_utils

    from lerobot_precise_labels.compat import robosuite_render as fix

    assert robosuite.__version__ in fix.CHECKED_ROBOSUITE_VERSIONS, (
        f"robosuite {robosuite.__version__}: re-check compat/robosuite_render.py and add the version")
    assert f"self.{fix.CONTEXT_ATTRIBUTE}" in inspect.getsource(binding_utils.MjSim), "MjSim's offscreen context moved"
    context = inspect.getsource(binding_utils.MjRenderContext)
    assert "self.gl_ctx" in context and "self.scn" in context, "MjRenderContext's GL context or scene moved"
    # the bug the binding exists for: robosuite's render does not make its own context current
    assert "make_current" not in inspect.getsource(binding_utils.MjRenderContext.render)


def test_remove_feature_still_keeps_the_removed_stats_and_the_fix_drops_them(lift_td_hd, tmp_path):
    """On a real dataset: LeRobot's remove_feature leaves the removed feature's per-episode
    statistics (the bug; this fails once LeRobot fixes it, and the workaround can go), and
    drop_stale_episode_columns leaves none and the rest as it was."""
    import lerobot
    from lerobot.datasets.dataset_tools import remove_feature
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.compat import lerobot_remove_feature as fix

    assert lerobot.__version__ in fix.CHECKED_LEROBOT_VERSIONS, (
        f"LeRobot {lerobot.__version__}: re-check compat/lerobot_remove_feature.py and add the version")
    assert tuple(inspect.signature(remove_feature).parameters) == fix.REMOVE_FEATURE_PARAMETERS
    source = LeRobotDataset("local/lift_td", root=lift_td_hd["td"])
    removed = ["audit.true_state"]
    assert removed[0] in source.meta.features
    slim = remove_feature(source, removed, output_dir=tmp_path / "slim", repo_id="local/slim")
    stale = fix.stale_episode_columns(slim, removed)
    assert stale and all(c.startswith("stats/audit.true_state/") for c in stale), stale
    kept = fix.stale_episode_columns(slim, ["observation.state"])
    fixed = fix.drop_stale_episode_columns(slim, removed)
    assert fix.stale_episode_columns(fixed, removed) == []
    assert fix.stale_episode_columns(fixed, ["observation.state"]) == kept and kept
    assert fixed.meta.total_episodes == source.meta.total_episodes == 3


def test_remove_feature_still_keeps_the_removed_video_locations_and_the_fix_drops_them(lift_td_hd, tmp_path):
    """On a real HD dataset: LeRobot's remove_feature of a video feature leaves its
    ``videos/<feature>/...`` episode columns (they slowed every training item read 1.57x on
    square), and drop_stale_episode_columns removes them, keeps the other videos' columns, and
    the result still reads its frames."""
    from lerobot.datasets.dataset_tools import remove_feature
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.compat import lerobot_remove_feature as fix

    source = LeRobotDataset("local/lift_hd", root=lift_td_hd["hd"])
    videos = sorted(source.meta.video_keys)
    assert len(videos) >= 2, videos
    removed, kept_video = [videos[0]], videos[1]
    slim = remove_feature(source, removed, output_dir=tmp_path / "slim", repo_id="local/slim")
    stale = fix.stale_episode_columns(slim, removed)
    assert any(c.startswith(f"videos/{removed[0]}/") for c in stale), stale  # the bug
    fixed = fix.drop_stale_episode_columns(slim, removed)
    assert fix.stale_episode_columns(fixed, removed) == []
    assert fix.stale_episode_columns(fixed, [kept_video]) == fix.stale_episode_columns(slim, [kept_video]) != []
    item = fixed[len(fixed) - 1]
    assert kept_video in item and removed[0] not in item
    assert fixed.meta.total_episodes == source.meta.total_episodes == 3


def test_card_validation_hook_is_what_huggingface_hub_still_needs(monkeypatch):
    import huggingface_hub
    from huggingface_hub import DatasetCard, RepoCard, constants

    from lerobot_precise_labels.compat import hf_card_validation as fix

    assert huggingface_hub.__version__ in fix.CHECKED_HUGGINGFACE_HUB_VERSIONS, (
        f"huggingface_hub {huggingface_hub.__version__}: re-check compat/hf_card_validation.py and add the version")
    assert fix.HARD_CODED_URL in inspect.getsource(RepoCard.validate), "RepoCard.validate no longer hard-codes its URL"
    card = DatasetCard("---\nlicense: apache-2.0\n---\n")
    monkeypatch.setattr(constants, "ENDPOINT", "http://127.0.0.1:9")  # nothing listens there
    with fix.card_validated_at_endpoint():
        assert card.validate() is None  # no request leaves
    assert "validate" not in DatasetCard.__dict__  # restored: RepoCard's own again

    def no_network():
        raise OSError("validate() asked for a session: it would post to huggingface.co")

    monkeypatch.setattr(huggingface_hub.repocard, "get_session", no_network)
    with pytest.raises(OSError, match="would post"):  # what the hook spares a push behind another endpoint
        card.validate()
