"""`label --poses_from`: another rule's labels on poses already tracked from the same input. The
labelled dataset is checked (made by `label` from this input, with the same tracking settings,
of the same episodes and frames) and its per-frame estimates read back."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lerobot_precise_labels.contract import QUALITY_FEATURES, RAW_STATE, SIDECAR, STATE_KEY, read_sidecar
from lerobot_precise_labels.labelling.dataset_io import episode_rows
from lerobot_precise_labels.labelling.episode import LabellerConfig, LabellingError, estimates_from_states
from lerobot_precise_labels.labelling.tracker import FrameEstimate

if TYPE_CHECKING:
    from lerobot_precise_labels.labelling.transform import LabelConfig


# labeller settings applied after tracking (smoothers, action and gripper rules): --poses_from
# may change them; every other setting changes the tracked poses and must match
SETTINGS_AFTER_TRACKING = ("action", "gripper_open_margin_m", "gripper_motion_m", "opening_smoothing_frames",
                           "gripper_noise_multiple", "pose_smoothing")


SMOOTHING_SETTINGS = ("opening_smoothing_frames", "pose_smoothing")


def reused_estimates(dataset, episode: int) -> tuple[list[FrameEstimate], np.ndarray]:
    """The per-frame estimates stored in a labelled dataset (its raw state, or its state when it
    was labelled before the smoothers existed, and its ``label.*`` columns), and its state."""
    rows = episode_rows(dataset, episode)
    cols = dataset.hf_dataset.with_format("numpy")[rows.start:rows.stop]
    state = np.asarray(cols[STATE_KEY], dtype=np.float32)
    raw = np.asarray(cols[RAW_STATE] if RAW_STATE in cols else state, dtype=np.float64)
    quality = {k.split(".", 1)[1]: np.asarray(cols[k]).reshape(len(raw)) for k in QUALITY_FEATURES}
    return estimates_from_states(raw, quality), state


def flat_settings(record: dict, prefix: str = "") -> dict:
    """{"tracker.icp.max_iterations": 30, ...}: nested settings as dotted flag names (JSON values)."""
    flat = {}
    for key, value in json.loads(json.dumps(record)).items():
        if isinstance(value, dict):
            flat.update(flat_settings(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def check_poses_from(cfg: LabelConfig, labeller: LabellerConfig, frames: list[int]) -> dict:
    """Refuse a ``--poses_from`` dataset that was not labelled from this input with these tracking
    settings; returns its ``labelling`` record."""
    src = cfg.poses_from
    if not (src / "meta" / "info.json").exists():
        raise LabellingError(f"--poses_from={src}: not a LeRobot dataset (no meta/info.json)")
    sidecar = read_sidecar(src)
    record = sidecar.labelling
    if not sidecar.labelled or not record:
        raise LabellingError(f"--poses_from={src}: not a dataset written by `label` (no labelling record in {SIDECAR})")
    if record.get("oracle"):
        raise LabellingError(f"--poses_from={src}: its poses are the oracle's ground truth, not estimates")
    if Path(record.get("source_dataset", "")).resolve() != cfg.input_root.resolve():
        raise LabellingError(f"--poses_from={src} was labelled from {record.get('source_dataset')}, "
                             f"not from --input_root={cfg.input_root}")
    # read back through the config, so a record of an older layout (e.g. the flat tracker settings)
    # compares by value
    stored = LabellerConfig.from_record(record["labeller"]).to_record()
    theirs = flat_settings({k: v for k, v in stored.items() if k not in SETTINGS_AFTER_TRACKING})
    ours = flat_settings({k: v for k, v in labeller.to_record().items() if k not in SETTINGS_AFTER_TRACKING})
    if differ := sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k)):
        shown = ", ".join(f"--labeller.{k}={theirs.get(k)} (this run: {ours.get(k)})" for k in differ)
        raise LabellingError(f"--poses_from={src} was tracked with other labeller settings: {shown}; "
                             "pass the same ones or label without --poses_from")
    info = json.loads((src / "meta" / "info.json").read_text())
    if info.get("total_frames") != sum(frames) or info.get("total_episodes") != len(frames):
        raise LabellingError(f"--poses_from={src} has {info.get('total_episodes')} episodes / "
                             f"{info.get('total_frames')} frames; the input has {len(frames)} / {sum(frames)}")
    return {**record, "has_raw_state": RAW_STATE in info.get("features", {})}
