"""threading_d0: our robosuite 1.5 Threading (MimicGen Threading D0 behaviour) builds on both
arms, the scripted demonstrator solves it, and the success check is geometric: a needle lying
on the table, or with its tip beside the ring, is a failure."""

import numpy as np
import pytest
from conftest import ROBOTS, check_scene_builds, check_scripted_episode_succeeds, scene

from lerobot_precise_labels.sim.factory import make_env
from lerobot_precise_labels.sim.object_state import environment_state
from lerobot_precise_labels.sim.tasks import get_task, task_for_source_env
from lerobot_precise_labels.sim.tasks.threading_d0 import (
    NEEDLE_TIP_END_X_M,
    NEEDLE_X_RANGE_M,
    NEEDLE_Y_RANGE_M,
    RING_INNER_RADIUS_M,
)

TASK = "threading_d0"


def _place_needle(env, tip_depth_m: float, lateral_m=(0.0, 0.0), yaw_rad: float = -np.pi / 2):
    """Put the needle (axis along the threading direction) with its tip end `tip_depth_m` past the
    ring's mid-plane, shifted sideways by `lateral_m` (world x, z) from the ring's axis."""
    centre, axis = env.ring_frame()
    np.testing.assert_allclose(axis, [0.0, -1.0, 0.0], atol=1e-9)
    origin = centre + axis * (tip_depth_m - NEEDLE_TIP_END_X_M) + np.array([lateral_m[0], 0.0, lateral_m[1]])
    quat_wxyz = [np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)]
    env.sim.data.set_joint_qpos(env.needle.joints[0], np.concatenate([origin, quat_wxyz]))
    env.sim.forward()


def test_task_registry():
    spec = get_task("threading")
    assert spec.task_id == TASK and spec.env_name == "PreciseThreading"
    assert spec.instruction == "Thread the needle through the ring."
    assert task_for_source_env("Threading_D0") is spec and task_for_source_env("Threading") is spec


@pytest.mark.parametrize("robot", ROBOTS)
def test_scene_builds_on_both_arms(robot):
    env = scene(TASK, robot)
    check_scene_builds(env, "PreciseThreading")
    # D0 reset ranges (table frame) and a fixed tripod
    pos = env.sim.data.body_xpos[env.needle_body_id] - env.table_offset
    assert NEEDLE_X_RANGE_M[0] - 1e-6 <= pos[0] <= NEEDLE_X_RANGE_M[1] + 1e-6
    assert NEEDLE_Y_RANGE_M[0] - 1e-6 <= pos[1] <= NEEDLE_Y_RANGE_M[1] + 1e-6
    assert env.tripod.joints == []
    assert environment_state(env.sim, TASK).shape == (9,)


def test_reset_yaw_range_and_fixed_ring():
    env = make_env(TASK, "panda", render=False)
    rings, yaws = [], []
    for seed in range(6):
        env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        env.reset()
        rot = env.sim.data.body_xmat[env.needle_body_id].reshape(3, 3)
        yaws.append(np.arctan2(rot[1, 0], rot[0, 0]))
        rings.append(env.ring_frame()[0])
    env.close()
    assert all(-2 * np.pi / 3 - 1e-6 <= y <= -np.pi / 3 + 1e-6 for y in yaws)
    assert np.ptp(np.asarray(rings), axis=0).max() < 1e-9


@pytest.mark.parametrize("robot", ROBOTS)
def test_scripted_episode_succeeds(robot):
    check_scripted_episode_succeeds(TASK, robot)


def test_success_is_geometric():
    env = scene(TASK, "panda")
    assert not env._check_success()  # needle on the table
    _place_needle(env, tip_depth_m=0.04)
    assert env._check_success(), env.needle_threading_state()  # threaded (placed by hand)
    _place_needle(env, tip_depth_m=-0.02)
    assert not env._check_success()  # aligned but in front of the ring
    for lateral in ((RING_INNER_RADIUS_M + 0.012, 0.0), (0.0, -(RING_INNER_RADIUS_M + 0.012)), (0.05, 0.03)):
        _place_needle(env, tip_depth_m=0.04, lateral_m=lateral)
        assert not env._check_success(), lateral  # tip beside / below / off the ring
    _place_needle(env, tip_depth_m=0.04, yaw_rad=np.pi / 2)
    assert not env._check_success()  # tail first: the tip is not past the ring
    env.reset()


def test_generated_file_rebuilds_the_scene_and_replays_the_success(tmp_path):
    """`generate` writes robomimic env_args that rebuild PreciseThreading; the stored states
    replay to a threaded needle (start: not threaded)."""
    from _demo_files import generate_and_rebuild, solved_at

    env_name, env, states = generate_and_rebuild(TASK, tmp_path / "threading_panda.hdf5")
    assert env_name == "PreciseThreading"
    assert not solved_at(env, states[0])
    assert solved_at(env, states[-1]), env.needle_threading_state()
    env.close()
