"""The rig: every task builds on both arms with the painted gripper and all cameras, and one
absolute world-frame action means the same tool pose on either arm."""

import numpy as np
import pytest
from conftest import ROBOTS, TASKS, scene
from scipy.spatial.transform import Rotation

from lerobot_precise_labels.sim.demonstrators.base import top_down_rotation
from lerobot_precise_labels.sim.factory import env_args, make_env_from_args
from lerobot_precise_labels.sim.ground_truth import tool_state
from lerobot_precise_labels.sim.tasks import available_tasks, get_task
from lerobot_precise_labels.tool_colour import DEFAULT_TOOL_RGBA


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_scene_builds_with_painted_gripper_and_cameras(task, robot):
    env = scene(task, robot)
    model = env.sim.model
    assert type(env).__name__ == get_task(task).env_name
    assert env.robots[0].name == {"iiwa": "IIWA", "panda": "Panda"}[robot]
    for cam in [*env.rig.reconstruction_camera_names, "agentview", "wrist"]:
        assert model.camera_name2id(cam) >= 0
    assert len(env.rig.reconstruction_camera_names) >= 4
    assert env.rig.reconstruction_height_px >= 256
    painted = [model.geom_name2id(n) for n in env.painted_geom_names]
    assert len(painted) == 3  # hand + two fingers
    np.testing.assert_allclose(model.geom_rgba[painted], np.tile(DEFAULT_TOOL_RGBA, (3, 1)))
    assert not env._check_success(), "a task must not be solved at reset"
    arm = env.robots[0].part_controller_config["right"]
    assert (arm["input_type"], arm["input_ref_frame"]) == ("absolute", "world")


def test_paint_survives_hard_reset():
    args = env_args("lift", "panda", tool_rgba=(0.1, 0.2, 0.9, 1.0), render=False)
    args["env_kwargs"]["hard_reset"] = True  # robosuite rebuilds the whole sim at every reset
    env = make_env_from_args(args)
    for _ in range(2):
        env.reset()
        gid = env.sim.model.geom_name2id("gripper0_right_hand_visual")
        np.testing.assert_allclose(env.sim.model.geom_rgba[gid], [0.1, 0.2, 0.9, 1.0])
    env.close()


def test_same_action_same_tool_pose_on_both_arms():
    """Drive both arms to one absolute world target; the grip sites must agree."""
    target_pos = np.array([0.05, 0.08, 1.0])
    # tool pointing down, closing axis along world y (near both arms' start, inside joint limits)
    rotvec = Rotation.from_matrix(top_down_rotation(np.pi / 2 + 0.2)).as_rotvec()
    poses = {}
    for robot in ROBOTS:
        env = scene("lift", robot)
        for _ in range(60):
            env.step(np.concatenate([target_pos, rotvec, [-1.0]]))
        poses[robot] = tool_state(env.sim)
    for robot, pose in poses.items():
        assert np.linalg.norm(pose.pos_m - target_pos) < 0.01, robot
    angle = np.arccos(np.clip((np.trace(poses["iiwa"].rot.T @ poses["panda"].rot) - 1) / 2, -1, 1))
    assert np.linalg.norm(poses["iiwa"].pos_m - poses["panda"].pos_m) < 0.005
    assert np.rad2deg(angle) < 2.0


def test_task_registry_names_and_errors():
    assert {"lift", "stack", "square"} <= set(available_tasks())
    assert get_task("stack_d0").task_id == "stack" and get_task("Square_D0").task_id == "square"
    with pytest.raises(KeyError, match="unknown task 'coffee_d9'.*known tasks"):
        get_task("coffee_d9")
    with pytest.raises(KeyError, match="unknown robot"):
        env_args("lift", "ur5e")
