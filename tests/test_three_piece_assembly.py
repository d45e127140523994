"""three_piece_assembly_d0: our robosuite 1.5 Three Piece Assembly (MimicGen ThreePieceAssembly D0
behaviour) builds on both arms, the scripted demonstrator solves it, and the success check is
geometric: pieces on the table, piece 2 in the base, or piece 2 beside piece 1's socket fail."""

import numpy as np
import pytest
from conftest import ROBOTS, check_scene_builds, check_scripted_episode_succeeds, scene

from lerobot_precise_labels.sim.factory import make_env
from lerobot_precise_labels.sim.object_state import environment_state
from lerobot_precise_labels.sim.tasks import get_task, task_for_source_env
from lerobot_precise_labels.sim.tasks.three_piece_assembly_d0 import (
    PIECE1_PEG_LENGTH_M,
    PIECE1_X_RANGE_M,
    PIECE1_Y_RANGE_M,
    PIECE2_PEG_LENGTH_M,
    PIECE2_X_RANGE_M,
    PIECE2_Y_RANGE_M,
    PIECE_YAW_RANGE_RAD,
)

TASK = "three_piece_assembly_d0"


def _place(env, piece: str, socket: str | None, depth_m: float = 0.0, shift_m=(0.0, 0.0), at_xy=None,
           yaw_rad: float = 0.0):
    """Put `piece` upright with its peg bottom `depth_m` below `socket`'s top face, shifted by
    `shift_m` (world x, y) from its axis; or with `socket=None`, standing on the table at `at_xy`."""
    obj = env.piece1 if piece == "piece1" else env.piece2
    peg = obj.site_offsets["peg_bottom"]
    if socket is None:
        peg_bottom = np.array([*at_xy, env.table_offset[2]]) + np.array([0.0, 0.0, 0.0005])
        peg_bottom[:2] += env.table_offset[:2]
    else:
        top, _ = env.socket_frame(socket)
        peg_bottom = top + np.array([shift_m[0], shift_m[1], -depth_m])
    quat_wxyz = [np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)]
    env.sim.data.set_joint_qpos(obj.joints[0], np.concatenate([peg_bottom - peg, quat_wxyz]))
    env.sim.forward()


def _assembled(env):
    _place(env, "piece1", "base", PIECE1_PEG_LENGTH_M)
    _place(env, "piece2", "piece1", PIECE2_PEG_LENGTH_M)


def test_task_registry():
    spec = get_task("three_piece_assembly")
    assert spec.task_id == TASK and spec.env_name == "PreciseThreePieceAssembly"
    for name in ("ThreePieceAssembly_D0", "ThreePieceAssembly"):
        assert task_for_source_env(name) is spec


@pytest.mark.parametrize("robot", ROBOTS)
def test_scene_builds_on_both_arms(robot):
    env = scene(TASK, robot)
    check_scene_builds(env, "PreciseThreePieceAssembly")
    assert env.base.joints == []  # the base is fixed
    np.testing.assert_allclose(env.sim.data.body_xpos[env.base_body_id][:2], env.table_offset[:2], atol=1e-9)
    assert environment_state(env.sim, TASK).shape == (18,)


def test_reset_ranges():
    env = make_env(TASK, "panda", render=False)
    for seed in range(8):
        env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        env.reset()
        for bid, xr, yr in ((env.piece1_body_id, PIECE1_X_RANGE_M, PIECE1_Y_RANGE_M),
                            (env.piece2_body_id, PIECE2_X_RANGE_M, PIECE2_Y_RANGE_M)):
            pos = env.sim.data.body_xpos[bid] - env.table_offset
            assert xr[0] - 1e-6 <= pos[0] <= xr[1] + 1e-6 and yr[0] - 1e-6 <= pos[1] <= yr[1] + 1e-6
            rot = env.sim.data.body_xmat[bid].reshape(3, 3)
            yaw = np.arctan2(rot[1, 0], rot[0, 0])
            assert PIECE_YAW_RANGE_RAD[0] - 1e-6 <= yaw <= PIECE_YAW_RANGE_RAD[1] + 1e-6
            assert rot[2, 2] > 0.999  # upright, standing on its peg
    env.close()


@pytest.mark.parametrize("robot", ROBOTS)
def test_scripted_episode_succeeds(robot):
    check_scripted_episode_succeeds(TASK, robot)


def test_success_is_geometric():
    env = scene(TASK, "panda")
    assert not env._check_success()  # both pieces on the table
    _assembled(env)
    assert env._check_success(), (env.insertion_state("piece1", "base"), env.insertion_state("piece2", "piece1"))
    _assembled(env)
    _place(env, "piece2", None, at_xy=(-0.1, 0.15))
    assert not env._check_success()  # piece 1 in the base, piece 2 on the table
    _place(env, "piece1", None, at_xy=(-0.1, -0.15))
    _place(env, "piece2", "base", PIECE2_PEG_LENGTH_M)
    assert not env._check_success()  # piece 2 in the base, piece 1 on the table
    _place(env, "piece2", "piece1", PIECE2_PEG_LENGTH_M)
    assert not env._check_success()  # piece 2 on piece 1, but piece 1 on the table
    _assembled(env)
    _place(env, "piece2", "piece1", -0.002)
    assert not env._check_success()  # piece 2 above piece 1's socket, not inserted
    _place(env, "piece2", "piece1", PIECE2_PEG_LENGTH_M, shift_m=(0.012, 0.0))
    assert not env._check_success()  # beside the socket's axis (impossible physically, still no success)
    env.reset()


def test_generated_file_rebuilds_the_scene_and_replays_the_success(tmp_path):
    """`generate` writes robomimic env_args that rebuild PreciseThreePieceAssembly; the stored
    states replay to an assembled tower (start: not assembled)."""
    from _demo_files import generate_and_rebuild, solved_at

    env_name, env, states = generate_and_rebuild(TASK, tmp_path / "three_piece_panda.hdf5")
    assert env_name == "PreciseThreePieceAssembly"
    assert not solved_at(env, states[0])
    assert solved_at(env, states[-1])
    env.close()
