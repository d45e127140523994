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
    reader._query_hf_dataset = _query_hf_dataset
    return True


def uninstall() -> None:
    from lerobot.datasets import dataset_reader

    if "query" in _ORIGINAL:
        dataset_reader.DatasetReader._query_hf_dataset = _ORIGINAL.pop("query")
