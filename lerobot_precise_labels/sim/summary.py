"""`lerobot-precise-labels summarise`: what a generated file holds, and a picture of it.

The snapshot re-renders one frame of the first demo from every rig camera (the file's
``env_args`` rebuild the scene; its ``states`` put the scene where it was), so one glance shows
that the painted tool is seen from several sides.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from lerobot_precise_labels.io.robomimic_hdf5 import PROGRESS_ATTR, demo_names


@dataclass
class SummariseConfig:
    input: Path = Path("runs/lift_iiwa.hdf5")
    snapshot: Path | None = None  # PNG of frame `snapshot_frame` of demo_0 from every rig camera
    snapshot_frame: int = -1  # -1: the middle of the episode


def summarise_file(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        gen = json.loads(data.attrs[PROGRESS_ATTR]) if PROGRESS_ATTR in data.attrs else {}
        lengths = [int(data[d].attrs["num_samples"]) for d in demo_names(f)]
        openings = np.concatenate([data[d]["obs/tool_opening_m"][()][:, 0] for d in demo_names(f)]) if lengths else []
    attempts = gen.get("next_attempt", len(lengths))
    return {
        "file": str(path),
        "env_name": env_args["env_name"],
        "robot": env_args["env_kwargs"]["robots"],
        "task": gen.get("task"),
        "episodes": len(lengths),
        "frames": int(sum(lengths)),
        "episode_length_median": float(np.median(lengths)) if lengths else 0.0,
        "attempts": attempts,
        "failed_attempts": gen.get("failed_attempts", 0),
        "success_rate": (attempts - gen.get("failed_attempts", 0)) / attempts if attempts else None,
        "tool_opening_mm_range": [round(float(np.min(openings)) * 1000, 1), round(float(np.max(openings)) * 1000, 1)]
        if len(openings) else None,
        "reconstruction_cameras": [c["name"] for c in env_args["env_kwargs"]["rig"]["reconstruction_cameras"]],
    }


def summarise(cfg: SummariseConfig) -> dict:
    """``summarise``: :func:`summarise_file`, plus the snapshot's path when one is asked for."""
    summary = summarise_file(cfg.input)
    if cfg.snapshot is not None:
        summary["snapshot"] = str(render_snapshot(cfg.input, cfg.snapshot, cfg.snapshot_frame))
    return summary


def render_snapshot(path: Path, png: Path, frame: int = -1) -> Path:
    from PIL import Image

    from lerobot_precise_labels.sim.cameras import render_rgb
    from lerobot_precise_labels.sim.factory import make_env_from_args

    with h5py.File(path, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        states = f["data"][demo_names(f)[0]]["states"][()]
    env = make_env_from_args(env_args)
    env.reset()
    env.sim.set_state_from_flattened(states[len(states) // 2 if frame < 0 else frame])
    env.sim.forward()
    rig = env.rig
    size = rig.reconstruction_height_px
    tiles = [render_rgb(env.sim, cam, size, rig.reconstruction_width_px) for cam in rig.reconstruction_camera_names]
    for cam in rig.policy_cameras:  # policy views, upscaled to the same height for the sheet
        img = Image.fromarray(render_rgb(env.sim, cam, rig.policy_height_px, rig.policy_width_px))
        tiles.append(np.asarray(img.resize((size, size), Image.NEAREST)))
    env.close()
    png.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(tiles, axis=1)).save(png)
    return png
