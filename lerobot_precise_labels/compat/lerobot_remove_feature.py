"""LeRobot 0.6.1's ``dataset_tools.remove_feature`` leaves the removed features' statistics in
the episode metadata.

It copies ``meta/episodes`` as it is, the ``stats/<feature>/...`` columns of the removed
features included; a later ``delete_episodes`` on the result then fails validating them
("Shape of quantile 'min' must be (3,1,1)"), because it reshapes only the statistics of
features that still exist. It also keeps the removed videos' ``videos/<feature>/...`` location
columns, and every item read builds the whole episode row: a square HD dataset slimmed to its
low-dim columns (161 episode columns against 129) fetched a 64-sample training batch in
0.057 s, 0.036 s once they were dropped, and the TD one in 0.038 s (medians of 5 x 640 items;
LeRobot's ``data_s`` was 0.065 against 0.039 s in ``lerobot-train``; docs/results/2026-12-19-policy_square.md).
:func:`drop_stale_episode_columns` removes both kinds of column, which makes
the metadata what a dataset created without the features would hold.

Checked against (tests/test_compat.py): ``remove_feature(dataset, feature_names, output_dir,
repo_id)`` and the bug itself, on a real dataset.
"""

from __future__ import annotations

CHECKED_LEROBOT_VERSIONS = ("0.6.1",)
REMOVE_FEATURE_PARAMETERS = ("dataset", "feature_names", "output_dir", "repo_id")


def _episode_tables(dataset):
    import pandas as pd

    for path in sorted((dataset.root / "meta" / "episodes").rglob("*.parquet")):
        yield path, pd.read_parquet(path)


def _stale(columns, removed: list[str]) -> list[str]:
    prefixes = tuple(p for k in removed for p in (f"stats/{k}/", f"videos/{k}/"))
    return [c for c in columns if c.startswith(prefixes)]


def stale_episode_columns(dataset, removed: list[str]) -> list[str]:
    """The episode-metadata columns of ``dataset`` that still hold statistics or video locations
    of ``removed``."""
    return sorted({c for _, table in _episode_tables(dataset) for c in _stale(table.columns, removed)})


def drop_stale_episode_columns(dataset, removed: list[str]):
    """``dataset`` (the output of ``remove_feature(..., removed)``) reopened without the removed
    features' per-episode statistics and video locations."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    for path, table in _episode_tables(dataset):
        if stale := _stale(table.columns, removed):
            table.drop(columns=stale).to_parquet(path, index=False)
    return LeRobotDataset(dataset.repo_id, root=dataset.root)
