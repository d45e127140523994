"""Labelling accuracy on a real converted episode (Lift, iiwa, default 256 px rig).

The episode is cut to its first 80 frames: the gripper opens, approaches, descends and
closes on the cube, so pose, opening and both gripper commands are exercised. The thresholds
are set just above what the labeller achieves, so they fail when labels degrade.
"""

from __future__ import annotations

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
from lerobot_precise_labels.geometry import matrix_from_rot6d, rotation_angle_deg
from lerobot_precise_labels.labelling.episode import (
    LabellerConfig,
    LabellingError,
    dataset_camera_frames,
    gripper_commands,
    label_episode,
)
from lerobot_precise_labels.sim.generate import GenerateConfig, generate
from test_convert import _shorten

FRAMES = 80


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    d = tmp_path_factory.mktemp("label")
    full = d / "lift_iiwa_full.hdf5"
    generate(GenerateConfig(task="lift", robot="iiwa", episodes=1, seed=0, output=full), show_progress=False)
    src = _shorten(full, d / "lift_iiwa.hdf5", frames=FRAMES)
    convert(ConvertConfig(input=src, output_root=d / "hd", repo_id="local/label_hd", workers=2), show_progress=False)
    ds = LeRobotDataset("local/label_hd", root=d / "hd", depth_output_unit="m")
    frames = list(dataset_camera_frames(ds, 0))
    truth = np.stack([ds[i]["audit.true_state"].numpy() for i in range(FRAMES)])
    commanded = np.stack([ds[i]["audit.commanded_action"].numpy() for i in range(FRAMES)])
    return ds, frames, truth, commanded


def _errors(state, truth):
    pos_mm = np.linalg.norm(state[:, :3] - truth[:, :3], axis=1) * 1000
    rot_deg = rotation_angle_deg(matrix_from_rot6d(state[:, 3:9]), matrix_from_rot6d(truth[:, 3:9]))
    open_mm = np.abs(state[:, 9] - truth[:, 9]) * 1000
    return pos_mm, rot_deg, open_mm


def test_labels_are_accurate(episode):
    _, frames, truth, commanded = episode
    labels = label_episode(frames, LabellerConfig())
    pos, rot, opening = _errors(labels.state, truth)
    ok = ~labels.flagged
    assert ok.mean() >= 0.95
    assert np.median(pos[ok]) <= 1.5 and np.percentile(pos[ok], 95) <= 3.0, (np.median(pos), np.percentile(pos, 95))
    assert np.median(rot[ok]) <= 0.5 and np.percentile(rot[ok], 95) <= 1.5, (np.median(rot), np.percentile(rot, 95))
    assert np.median(opening[ok]) <= 1.5, np.median(opening)
    assert pos[ok].max() < 5.0, "an unflagged frame is badly wrong"
    # the action is the next frame's estimated pose
    np.testing.assert_array_equal(labels.action[:-1, :9], labels.state[1:, :9])
    # the symmetric half-turn is resolved to the ground truth's convention (180 deg otherwise)
    assert rot.max() < 5.0
    agreement = np.mean(np.sign(labels.action[:, 9]) == np.sign(commanded[:, 9]))
    assert agreement >= 0.9, agreement


def test_tracking_recovers_after_a_jump(episode):
    _, frames, truth, _ = episode
    order = list(range(0, 20)) + list(range(60, FRAMES))  # the tool jumps 40 frames ahead
    labels = label_episode([frames[i] for i in order], LabellerConfig())
    pos, rot, _ = _errors(labels.state, truth[order])
    after = slice(21, None)
    assert np.median(pos[after]) <= 1.5 and rot[after].max() < 5.0


def test_absent_colour_fails_clearly(episode):
    _, frames, _, _ = episode
    with pytest.raises(LabellingError, match=r"episode 0: the tool was never found.*rgba=\(0\.0, 0\.0, 1\.0"):
        label_episode(frames[:3], LabellerConfig(tool_rgba=(0.0, 0.0, 1.0, 1.0)), episode_name="episode 0")


def test_dataset_without_depth_or_millimetre_read_back_is_refused(episode):
    ds, _, _, _ = episode
    mm = LeRobotDataset(ds.repo_id, root=ds.root)  # default millimetre read-back
    with pytest.raises(LabellingError, match="depth_output_unit='m'"):
        next(dataset_camera_frames(mm, 0))


def test_gripper_command_rule():
    # open (init 43 mm) -> fully open -> closing onto a 40 mm cube -> held -> released
    o = np.array([43, 50, 60, 70, 78, 80, 80, 80, 70, 55, 42, 40, 40, 40, 40, 45, 55, 70, 80, 80]) / 1000
    cmd = gripper_commands(o, lookahead=2)
    assert list(cmd[:6]) == [-1] * 6  # opening / fully open
    assert list(cmd[6:13]) == [1] * 7  # closing (seen 2 frames ahead) and holding
    assert list(cmd[13:]) == [-1] * 7  # releasing: the command leads the fingers by the lookahead
