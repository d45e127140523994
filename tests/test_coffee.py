"""coffee_d1 / coffee_d0: our robosuite 1.5 Coffee (MimicGen Coffee behaviour) builds on both
arms, the scripted demonstrator solves it, and the success check is geometric: a pod on the
table, or a pod in the holder with the lid open, is a failure."""

import numpy as np
import pytest
from conftest import ROBOTS, check_scene_builds, check_scripted_episode_succeeds, scene

from lerobot_precise_labels.sim.factory import make_env
from lerobot_precise_labels.sim.object_state import environment_state
from lerobot_precise_labels.sim.tasks import get_task, task_for_source_env
from lerobot_precise_labels.sim.tasks.coffee import (
    D0_MACHINE_POS_M,
    D0_MACHINE_YAW_RAD,
    D1_MACHINE_X_RANGE_M,
    D1_MACHINE_Y_RANGE_M,
    D1_POD_X_RANGE_M,
    D1_POD_Y_RANGE_M,
    LID_OPEN_RAD,
    POD_HALF_HEIGHT_M,
    free_joint,
)

TASK = "coffee_d1"


def _place(env, pod_in_holder: bool, lid_rad: float):
    centre, rot = env.holder_frame()
    if pod_in_holder:
        pos = centre + rot[:, 2] * (POD_HALF_HEIGHT_M + 0.001)
        env.sim.data.set_joint_qpos(free_joint(env.pod), np.concatenate([pos, [1.0, 0.0, 0.0, 0.0]]))
    env.sim.data.set_joint_qpos(env.lid_joint_name, lid_rad)
    env.sim.forward()


def test_task_registry():
    spec = get_task("coffee")
    assert spec.task_id == TASK and spec.env_name == "PreciseCoffee"
    assert task_for_source_env("Coffee_D1") is spec
    assert task_for_source_env("Coffee_D0") is get_task("coffee_d0")
    assert get_task("coffee_d0").env_name == "PreciseCoffeeD0"


@pytest.mark.parametrize("robot", ROBOTS)
def test_scene_builds_on_both_arms(robot):
    env = scene(TASK, robot)
    check_scene_builds(env, "PreciseCoffee")
    assert abs(env.lid_angle_rad() - LID_OPEN_RAD) < 0.02  # starts open
    machine = env.sim.data.body_xpos[env.machine_body_id] - env.table_offset
    pod = env.sim.data.body_xpos[env.pod_body_id] - env.table_offset
    assert D1_MACHINE_X_RANGE_M[0] - 1e-3 <= machine[0] <= D1_MACHINE_X_RANGE_M[1] + 1e-3
    assert D1_MACHINE_Y_RANGE_M[0] - 1e-3 <= machine[1] <= D1_MACHINE_Y_RANGE_M[1] + 1e-3
    assert D1_POD_X_RANGE_M[0] - 1e-3 <= pod[0] <= D1_POD_X_RANGE_M[1] + 1e-3
    assert D1_POD_Y_RANGE_M[0] - 1e-3 <= pod[1] <= D1_POD_Y_RANGE_M[1] + 1e-3
    assert environment_state(env.sim, TASK).shape == (27,)


def test_d0_machine_is_fixed():
    env = make_env("coffee_d0", "panda", render=False)
    poses = []
    for seed in range(3):
        env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        env.reset()
        rot = env.sim.data.body_xmat[env.machine_body_id].reshape(3, 3)
        pos = env.sim.data.body_xpos[env.machine_body_id] - env.table_offset
        poses.append([pos[0], pos[1], np.arctan2(rot[1, 0], rot[0, 0])])
    env.close()
    np.testing.assert_allclose(np.asarray(poses), np.tile([*D0_MACHINE_POS_M, D0_MACHINE_YAW_RAD], (3, 1)), atol=2e-3)


@pytest.mark.parametrize("robot", ROBOTS)
def test_scripted_episode_succeeds(robot):
    check_scripted_episode_succeeds(TASK, robot)


def test_success_is_geometric():
    env = scene(TASK, "panda")
    assert not env._check_success()  # pod on the table, lid open
    _place(env, pod_in_holder=False, lid_rad=0.0)
    assert not env._check_success()  # lid closed but the pod still on the table
    _place(env, pod_in_holder=True, lid_rad=LID_OPEN_RAD)
    assert env.pod_in_holder() and not env._check_success()  # pod in, lid open
    _place(env, pod_in_holder=True, lid_rad=0.5)
    assert not env._check_success()  # lid half closed
    _place(env, pod_in_holder=True, lid_rad=0.0)
    assert env._check_success(), env.pod_in_holder_state()  # placed by hand: solved
    env.reset()


def test_generated_file_rebuilds_the_scene_and_replays_the_success(tmp_path):
    """`generate` writes robomimic env_args that rebuild PreciseCoffee; the stored states (the
    machine's free joint included) replay to a solved scene (start: not solved)."""
    from _demo_files import generate_and_rebuild, solved_at

    env_name, env, states = generate_and_rebuild(TASK, tmp_path / "coffee_panda.hdf5")
    assert env_name == "PreciseCoffee"
    assert not solved_at(env, states[0])
    assert solved_at(env, states[-1]), env.pod_in_holder_state()
    env.close()
