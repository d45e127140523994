"""Fast ``delta_timestamps`` queries for LeRobot 0.6.1 datasets (a training-loop speed fix).

What goes wrong: every sample with ``delta_timestamps`` calls
``DatasetReader._query_hf_dataset``, which reads each key as
``self.hf_dataset[key][relative_indices]``. In ``datasets`` 4.x each such read builds a new
``Dataset`` view whose schema is deep-copied, so a 64-sample batch of a low-dim dataset (state,
environment state, 16 future actions) took 0.53 s here against ~0.3 s for the diffusion
policy's forward + backward: most of a training step was spent outside the model
(``benchmarks/policy_lowdim.py`` reports LeRobot's ``data_s`` / ``updt_s``).

The fix: the non-video columns of the loaded ``hf_dataset`` are converted once to tensors
(kept per reader and dropped when the reader loads another ``hf_dataset``), and the query
indexes them. The result is the same tensors (same dtype, values and shape: tested against
the original on a real dataset); video keys are untouched.

The rest of a sample costs as much again: ``DatasetReader.get_item`` reads the frame's own row
through ``datasets``' formatter and its episode's bounds through a row of ``meta.episodes``
(about 1.8 ms a sample, 0.06 s of a 64-sample batch, a quarter of a low-dim training step). For
a dataset with only numeric columns and no video, image transform or depth unit (the low-dim
training mixes), :func:`_get_item` reads the row from the same column tensors and the bounds
from arrays built once; anything else goes to LeRobot's own ``get_item``.

Installed by :func:`install` when ``lerobot_precise_labels.envs`` is imported, which
``lerobot-train`` does through the plugin ``lerobot_env_precise_labels`` (plugins/); set
``LEROBOT_PRECISE_LABELS_COMPAT=0`` to keep LeRobot's original.
"""

from __future__ import annotations

import os

import numpy as np

CHECKED_LEROBOT_VERSIONS = ("0.6.1",)
# the line of the original whose cost this removes; the test fails when it changes
HOOKED_SOURCE_LINE = "result[key] = torch.stack(self.hf_dataset[key][relative_indices])"
_CACHE_ATTR = "_precise_labels_column_cache"
# what _get_item does again for a low-dim dataset, as LeRobot 0.6.1 writes it (the test fails
# when one changes)
HOOKED_ITEM_LINES = ("item = self.hf_dataset[idx]", 'abs_idx = item["index"].item()',
                     "self._get_query_indices(abs_idx, ep_idx)", 'item["task"] = self._meta.tasks.iloc[task_idx].name')
HOOKED_INDEX_LINES = ('ep_start = ep["dataset_from_index"]', 'ep_end = ep["dataset_to_index"]',
                      "max(ep_start, min(ep_end - 1, abs_idx + delta))",
                      "(abs_idx + delta < ep_start) | (abs_idx + delta >= ep_end)")


def _columns(reader) -> dict:
    """Tensors of the reader's non-video columns, built once per loaded ``hf_dataset``."""
    import torch

    cache = getattr(reader, _CACHE_ATTR, None)
    if cache is None or cache[0] is not reader.hf_dataset:
        table = reader.hf_dataset.with_format("numpy")
        video = set(reader._meta.video_keys)
        cols = {}
        for key in reader.hf_dataset.column_names:
            if key in video or len(reader.hf_dataset) == 0:
                continue
            try:
                col = torch.from_numpy(np.ascontiguousarray(np.stack(table[key])))
            except (TypeError, ValueError):  # strings, ragged lists: left to the original path
                continue
            # the original's own answer for one row fixes dtype and shape; anything else is left to it
            ref = torch.stack(reader.hf_dataset[key][[0]])
            if ref.shape[1:] != col.shape[1:]:
                continue
            cols[key] = col.to(ref.dtype)
        cache = (reader.hf_dataset, cols)
        setattr(reader, _CACHE_ATTR, cache)
    return cache[1]


def _query_hf_dataset(self, query_indices: dict[str, list[int]]) -> dict:
    cols = _columns(self)
    result: dict = {}
    missing: dict = {}
    for key, q_idx in query_indices.items():
        if key in self._meta.video_keys:
            continue
        if key not in cols:
            missing[key] = q_idx
            continue
        rel = q_idx if self._absolute_to_relative_idx is None else [self._absolute_to_relative_idx[i] for i in q_idx]
        result[key] = cols[key][rel]
    if missing:
        result.update(_ORIGINAL["query"](self, missing))
    return result


_ORIGINAL: dict = {}
_BOUNDS_ATTR = "_precise_labels_episode_bounds"


def _episode_bounds(reader) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(first index, end index) of every episode row of ``meta.episodes`` and the task names in
    ``meta.tasks`` order, built once per loaded metadata."""
    meta = reader._meta
    cache = getattr(reader, _BOUNDS_ATTR, None)
    if cache is None or cache[0] is not meta.episodes or cache[1] is not meta.tasks:
        episodes = meta.episodes.with_format("numpy") if hasattr(meta.episodes, "with_format") else meta.episodes
        starts = np.asarray(episodes["dataset_from_index"], np.int64)
        ends = np.asarray(episodes["dataset_to_index"], np.int64)
        cache = (meta.episodes, meta.tasks, (starts, ends, [str(name) for name in meta.tasks.index]))
        setattr(reader, _BOUNDS_ATTR, cache)
    return cache[2]


def _fast_item_possible(reader, cols: dict) -> bool:
    return (not reader._meta.video_keys and reader._image_transforms is None
            and not getattr(reader, "_image_depth_units", None) and set(reader.hf_dataset.column_names) <= set(cols))


def _get_item(self, idx) -> dict:
    cols = _columns(self)
    if not isinstance(idx, int | np.integer) or not _fast_item_possible(self, cols):
        return _ORIGINAL["get_item"](self, idx)
    item = {key: col[idx] for key, col in cols.items()}
    ep_idx, abs_idx = int(item["episode_index"]), int(item["index"])
    starts, ends, tasks = _episode_bounds(self)
    if self.delta_indices is not None:
        import torch

        start, end = int(starts[ep_idx]), int(ends[ep_idx])
        query, padding = {}, {}
        for key, deltas in self.delta_indices.items():
            wanted = [abs_idx + d for d in deltas]
            query[key] = [min(max(i, start), end - 1) for i in wanted]
            padding[f"{key}_is_pad"] = torch.tensor([i < start or i >= end for i in wanted], dtype=torch.bool)
        item.update(padding)
        item.update(self._query_hf_dataset(query))
    item["task"] = tasks[int(item["task_index"])]
    return item


def install() -> bool:
    """Hook the query (idempotent); False when disabled or when LeRobot is another version."""
    if os.environ.get("LEROBOT_PRECISE_LABELS_COMPAT", "1") == "0":
        return False
    import lerobot
    from lerobot.datasets import dataset_reader

    if lerobot.__version__ not in CHECKED_LEROBOT_VERSIONS:
        return False  # unchecked internals: keep LeRobot's own code
    reader = dataset_reader.DatasetReader
    if reader._query_hf_dataset is _query_hf_dataset:
        return True
    _ORIGINAL["query"] = reader._query_hf_dataset
    _ORIGINAL["get_item"] = reader.get_item
    reader._query_hf_dataset = _query_hf_dataset
    reader.get_item = _get_item
    return True


def uninstall() -> None:
    from lerobot.datasets import dataset_reader

    if "query" in _ORIGINAL:
        dataset_reader.DatasetReader._query_hf_dataset = _ORIGINAL.pop("query")
        dataset_reader.DatasetReader.get_item = _ORIGINAL.pop("get_item")
