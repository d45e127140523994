"""Demonstrations that start with the tool at the test robot's home pose (sim/start_pose.py).

Measured on lift: the Panda's robosuite home holds the tool 7.5 deg off vertical and ~1 cm from
the iiwa's; with ``start_at_home_of="panda"`` the iiwa's home joint configuration is solved so
that its tool sits exactly there (before robosuite's joint noise).
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from lerobot_precise_labels.geometry import rotation_angle_deg
from lerobot_precise_labels.sim.factory import make_env
from lerobot_precise_labels.sim.generate import GenerateConfig, generate
from lerobot_precise_labels.sim.start_pose import ToolPose, home_tool_pose


def _tool_pose(env) -> tuple[np.ndarray, np.ndarray]:
    site = env.robots[0].eef_site_id["right"]
    return np.array(env.sim.data.site_xpos[site]), np.array(env.sim.data.site_xmat[site]).reshape(3, 3)


def _start_poses(task: str, robot: str, start: ToolPose | None, resets: int = 4, noise: bool = True):
    env = make_env(task, robot, render=False, seed=5, start_tool_pose=None if start is None else start.to_dict())
    if not noise:
        env.deterministic_reset = True
    try:
        poses = []
        for _ in range(resets):
            env.reset()
            poses.append(_tool_pose(env))
        return poses
    finally:
        env.close()


def _rot(pose: ToolPose) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    w, x, y, z = pose.quat_wxyz
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def test_iiwa_starts_at_the_pandas_home_tool_pose():
    panda = home_tool_pose("lift", "panda")
    iiwa = home_tool_pose("lift", "iiwa")
    # the two homes really differ (else this test proves nothing)
    assert np.linalg.norm(np.subtract(panda.pos_m, iiwa.pos_m)) > 5e-3
    assert rotation_angle_deg(_rot(panda)[None], _rot(iiwa)[None])[0] > 5.0
    # without noise the iiwa's tool is exactly at the Panda's home, after a hard reset too
    for pos, R in _start_poses("lift", "iiwa", panda, resets=2, noise=False):
        assert np.linalg.norm(pos - np.asarray(panda.pos_m)) < 1e-4
        assert rotation_angle_deg(R[None], _rot(panda)[None])[0] < 0.01
    # with robosuite's joint noise the start poses spread around it as the Panda's do
    noisy = _start_poses("lift", "iiwa", panda)
    off = [np.linalg.norm(p - np.asarray(panda.pos_m)) for p, _ in noisy]
    assert 1e-4 < np.median(off) < 0.04


def test_generate_records_the_start_pose_and_the_episode_starts_there(tmp_path):
    out = tmp_path / "hd.hdf5"
    generate(GenerateConfig(task="lift", robot="iiwa", episodes=1, seed=2, output=out, start_at_home_of="panda"),
             show_progress=False)
    panda = home_tool_pose("lift", "panda")
    with h5py.File(out, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        assert env_args["env_kwargs"]["start_tool_pose"] == panda.to_dict()
        eef = np.asarray(f["data/demo_0/obs/robot0_eef_pos"][0])
    assert np.linalg.norm(eef - np.asarray(panda.pos_m)) < 0.04
    # the file's env_args rebuild the same scene: the rebuilt iiwa starts at the Panda's home too
    from lerobot_precise_labels.sim.factory import make_env_from_args

    args = json.loads(json.dumps(env_args))
    args["env_kwargs"]["has_offscreen_renderer"] = False
    env = make_env_from_args(args)
    try:
        env.deterministic_reset = True
        env.reset()
        assert np.linalg.norm(_tool_pose(env)[0] - np.asarray(panda.pos_m)) < 1e-4
    finally:
        env.close()


def test_bad_start_pose_is_refused():
    with pytest.raises(KeyError, match="unknown robot 'ur5'"):
        GenerateConfig(start_at_home_of="ur5")
    with pytest.raises(ValueError, match="unit quaternion"):
        ToolPose.from_dict({"pos_m": [0, 0, 1], "quat_wxyz": [1, 1, 0, 0]})
    with pytest.raises(RuntimeError, match="IK did not converge"):  # 3 m away: out of reach
        make_env("lift", "iiwa", render=False, start_tool_pose={"pos_m": [3.0, 0, 1], "quat_wxyz": [0, 1, 0, 0]})
