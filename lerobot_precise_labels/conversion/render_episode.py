"""Replay one source demo in our scene and write it as a one-episode LeRobot dataset.

Replay = set the stored state, ``forward``, render: no physics is re-simulated, so nothing
drifts. Each camera is rendered once per frame (RGB and depth come from the same draw).
Each episode becomes its own small dataset (a *shard*) so that worker processes can render
and encode in parallel and an interrupted conversion resumes at episode granularity; the
shards are aggregated afterwards with LeRobot's ``aggregate_datasets``.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_precise_labels.contract import (
    ACTION_KEY,
    AUDIT_COMMANDED_ACTION,
    AUDIT_TRUE_STATE,
    EMBODIMENT_CODES,
    ENVIRONMENT_STATE_KEY,
    ROBOT_TYPE,
    ROLE_CODES,
    STATE_KEY,
    STATE_SOURCE_CODES,
    depth_key,
    rgb_key,
)
from lerobot_precise_labels.conversion.scene_sync import apply_recorded_geom_sizes
from lerobot_precise_labels.conversion.sources import SourceDemo, load_demo
from lerobot_precise_labels.scale.progress import counted
from lerobot_precise_labels.sim.cameras import render_rgb, render_rgbd
from lerobot_precise_labels.sim.ground_truth import tool_state
from lerobot_precise_labels.sim.object_state import environment_state
from lerobot_precise_labels.sim.vectors import action_vector, state_vector


@dataclass
class EpisodeJob:
    source_path: str
    demo: SourceDemo
    scene_args: dict
    robot: str
    role: str  # "td" | "hd"
    task_id: str
    instruction: str
    features: dict
    fps: int
    shard_dir: str  # final location of the one-episode dataset
    depth_encoder: dict  # DepthEncoderConfig kwargs
    rgb_encoder: dict  # RGBEncoderConfig kwargs
    parallel_encoding: bool


_SCENES: dict[str, object] = {}


def _scene(scene_args: dict):
    """One rendering scene per worker process (and per scene configuration)."""
    from lerobot_precise_labels.sim.factory import make_env_from_args

    key = json.dumps(scene_args, sort_keys=True)
    if key not in _SCENES:
        args = json.loads(key)
        args["env_kwargs"]["has_offscreen_renderer"] = True
        env = make_env_from_args(args)
        env.reset()
        _SCENES[key] = env
    return _SCENES[key]


def close_scenes() -> None:
    """Close the scenes this process built (the in-process worker of ``--workers=1``)."""
    while _SCENES:
        _SCENES.popitem()[1].close()


def _quiet(encoder):
    """The encoder config with x265's console banner and statistics off (compat/ffmpeg_quiet.py)."""
    import dataclasses

    from lerobot_precise_labels.compat.ffmpeg_quiet import quiet_x265_options

    return dataclasses.replace(encoder, extra_options=quiet_x265_options(encoder.extra_options))


def commanded_actions(states_tool: np.ndarray, actions: np.ndarray, kind: str) -> np.ndarray:
    """(T, 10) commanded targets: the file's absolute actions, or the next reached pose."""
    if kind == "absolute":
        return np.stack([action_vector(a) for a in actions])
    nxt = np.concatenate([states_tool[1:, :9], states_tool[-1:, :9]], axis=0)  # pose at t+1, last repeats
    return np.concatenate([nxt, actions[:, 6:7]], axis=1).astype(np.float32)


def convert_episode(job: EpisodeJob) -> str:
    from lerobot.configs.video import DepthEncoderConfig, RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    env = _scene(job.scene_args)
    sim, rig = env.sim, env.rig
    states, actions, model_xml = load_demo(Path(job.source_path), job.demo)
    apply_recorded_geom_sizes(sim, model_xml)
    shard_dir = Path(job.shard_dir)
    tmp_dir = shard_dir.with_name(shard_dir.name + ".tmp")
    shutil.rmtree(tmp_dir, ignore_errors=True)

    frames = []
    for state in counted(states):
        sim.set_state_from_flattened(state)
        sim.forward()
        frame = {AUDIT_TRUE_STATE: state_vector(tool_state(sim))}
        if ENVIRONMENT_STATE_KEY in job.features:
            frame[ENVIRONMENT_STATE_KEY] = environment_state(sim, job.task_id)
        for cam in (c for c in rig.reconstruction_camera_names if rgb_key(c) in job.features):
            rgbd = render_rgbd(sim, cam, rig.reconstruction_height_px, rig.reconstruction_width_px)
            frame[rgb_key(cam)] = rgbd.rgb
            frame[depth_key(cam)] = rgbd.depth_m[..., None]
        for cam in (c for c in rig.policy_cameras if rgb_key(c) in job.features):
            frame[rgb_key(cam)] = render_rgb(sim, cam, rig.policy_height_px, rig.policy_width_px)
        frames.append(frame)
    true_states = np.stack([f[AUDIT_TRUE_STATE] for f in frames])
    commanded = commanded_actions(true_states, actions, job.demo.action_kind)

    source = "proprioception" if job.role == "td" else "ground_truth_placeholder"
    ds = LeRobotDataset.create(
        repo_id=f"shard/{shard_dir.name}", fps=job.fps, features=job.features, root=tmp_dir,
        robot_type=ROBOT_TYPE, use_videos=True, depth_encoder=_quiet(DepthEncoderConfig(**job.depth_encoder)),
        rgb_encoder=RGBEncoderConfig(**job.rgb_encoder),
    )
    for t, frame in enumerate(frames):
        frame[STATE_KEY] = true_states[t]  # TD: proprioception; HD: placeholder until labelled
        frame[ACTION_KEY] = commanded[t]
        frame[AUDIT_COMMANDED_ACTION] = commanded[t]
        frame["audit.embodiment"] = np.array([EMBODIMENT_CODES[job.robot]])
        frame["audit.role"] = np.array([ROLE_CODES[job.role]])
        frame["audit.state_source"] = np.array([STATE_SOURCE_CODES[source]])
        frame["audit.source_episode"] = np.array([job.demo.index])
        frame["task"] = job.instruction
        ds.add_frame(frame)
    ds.save_episode(parallel_encoding=job.parallel_encoding)
    ds.finalize()
    os.replace(tmp_dir, shard_dir)
    return str(shard_dir)
