"""`generate`: robomimic layout, exact replay of the ground truth, scripted success on every
(task, robot), and resume without lost or duplicated episodes."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
import robosuite
from conftest import ROBOTS, TASKS

import lerobot_precise_labels.sim.tasks  # noqa: F401 (registers the Precise* environments)
from lerobot_precise_labels.io.robomimic_hdf5 import demo_names, partial_path
from lerobot_precise_labels.sim.episode import run_attempt
from lerobot_precise_labels.sim.factory import make_env
from lerobot_precise_labels.sim.generate import GenerateConfig, generate
from lerobot_precise_labels.sim.ground_truth import tool_state


def _demo_arrays(path):
    with h5py.File(path, "r") as f:
        return [
            {k: f["data"][d][k][()] for k in ("states", "actions")} | {"attempt": int(f["data"][d].attrs["attempt_index"])}
            for d in demo_names(f)
        ]


@pytest.fixture(scope="module")
def lift_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "lift_iiwa.hdf5"
    summary = generate(GenerateConfig(task="lift", robot="iiwa", episodes=2, seed=3, output=out), show_progress=False)
    assert summary.episodes == 2
    return out


def test_file_follows_robomimic_layout(lift_file):
    with h5py.File(lift_file, "r") as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == "PreciseLift" and env_args["type"] == 1
        assert env_args["env_kwargs"]["robots"] == "IIWA"
        demos = demo_names(f)
        assert demos == ["demo_0", "demo_1"]
        total = 0
        for d in demos:
            g = data[d]
            n = int(g.attrs["num_samples"])
            total += n
            assert "<mujoco" in g.attrs["model_file"]
            assert g["states"].shape[0] == n and g["actions"].shape == (n, 7)
            assert g["rewards"].shape == (n,) and g["dones"][-1] == 1 and g["dones"][:-1].sum() == 0
            assert g["obs/tool_pos_m"].shape == (n, 3) and g["obs/tool_quat_xyzw"].shape == (n, 4)
            assert g["obs/tool_opening_m"].shape == (n, 1) and g["obs/object"].shape[0] == n
            assert set(np.unique(g["actions"][:, 6])) <= {-1.0, 1.0}
            # the gripper closes around the cube: opening goes from wide open to ~cube width
            assert g["obs/tool_opening_m"][0, 0] > 0.03 and g["obs/tool_opening_m"][-1, 0] < 0.045
        assert int(data.attrs["total"]) == total


def test_env_args_rebuild_the_scene_and_states_replay_ground_truth_exactly(lift_file):
    with h5py.File(lift_file, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        g = f["data/demo_1"]
        states, tool_pos, tool_quat, opening = (g[k][()] for k in
                                                ("states", "obs/tool_pos_m", "obs/tool_quat_xyzw", "obs/tool_opening_m"))
    kwargs = {**env_args["env_kwargs"], "has_offscreen_renderer": False}
    env = robosuite.make(env_args["env_name"], **kwargs)  # robomimic's way of rebuilding the scene
    env.reset()
    assert env.rig.reconstruction_camera_names and env.tool_rgba == tuple(env_args["env_kwargs"]["tool_rgba"])
    for t in range(0, len(states), 7):
        env.sim.set_state_from_flattened(states[t])
        env.sim.forward()
        tool = tool_state(env.sim)
        np.testing.assert_array_equal(tool.pos_m, tool_pos[t])
        np.testing.assert_allclose(tool.quat_xyzw, tool_quat[t], atol=1e-12)
        assert tool.opening_m == opening[t, 0]
    env.close()


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("robot", ROBOTS)
def test_scripted_demonstration_succeeds(task, robot):
    env = make_env(task, robot, render=False)
    record = run_attempt(env, task, base_seed=0, attempt_index=0)
    env.close()
    assert record.success, f"{task}/{robot}: scripted attempt 0 failed"
    assert 50 < record.num_samples < 500


def test_resume_continues_without_losing_or_duplicating(tmp_path):
    straight = tmp_path / "straight.hdf5"
    generate(GenerateConfig(task="lift", robot="panda", episodes=3, seed=5, output=straight), show_progress=False)

    resumed = tmp_path / "resumed.hdf5"
    cfg = GenerateConfig(task="lift", robot="panda", episodes=3, seed=5, output=resumed, max_attempts=1)
    with pytest.raises(RuntimeError, match="partial file kept"):
        generate(cfg, show_progress=False)  # stops after one attempt, as if interrupted
    assert not resumed.exists() and partial_path(resumed).exists()
    with h5py.File(partial_path(resumed), "a") as f:  # a demo group half-written when it died
        f.create_group("data/demo_1").create_dataset("states", data=np.zeros((3, 3)))
    with pytest.raises(FileExistsError, match="--resume"):
        generate(GenerateConfig(task="lift", robot="panda", episodes=3, seed=5, output=resumed), show_progress=False)
    with pytest.raises(ValueError, match="seed=5.*seed=6"):
        generate(GenerateConfig(task="lift", robot="panda", episodes=3, seed=6, output=resumed, resume=True),
                 show_progress=False)
    generate(GenerateConfig(task="lift", robot="panda", episodes=3, seed=5, output=resumed, resume=True),
             show_progress=False)
    assert resumed.exists() and not partial_path(resumed).exists()

    a, b = _demo_arrays(straight), _demo_arrays(resumed)
    assert [d["attempt"] for d in a] == [d["attempt"] for d in b] == [0, 1, 2]
    for da, db in zip(a, b, strict=False):
        np.testing.assert_array_equal(da["states"], db["states"])
        np.testing.assert_array_equal(da["actions"], db["actions"])

    # extending a finished file appends the next episodes
    generate(GenerateConfig(task="lift", robot="panda", episodes=4, seed=5, output=resumed, resume=True),
             show_progress=False)
    assert [d["attempt"] for d in _demo_arrays(resumed)] == [0, 1, 2, 3]

    # continuing a finished file writes the episodes after its own into a new file: the first
    # file and the new one hold what one longer run writes
    more = tmp_path / "more.hdf5"
    summary = generate(GenerateConfig(task="lift", robot="panda", episodes=1, seed=5, output=more,
                                      continue_from=straight), show_progress=False)
    assert summary.episodes == 1 and summary.attempts == 1
    [d3] = _demo_arrays(more)
    d_long = _demo_arrays(resumed)[3]
    assert d3["attempt"] == d_long["attempt"] == 3
    np.testing.assert_array_equal(d3["states"], d_long["states"])
    np.testing.assert_array_equal(d3["actions"], d_long["actions"])
    with h5py.File(more, "r") as f:
        assert json.loads(f["data"].attrs["precise_labels"])["continues"] == {"file": str(straight), "first_attempt": 3}
    # a file of another seed, robot or scene is refused by name before any simulation, as are
    # the output itself and an unfinished file
    with pytest.raises(ValueError, match="continue_from=.*straight.hdf5.*seed=5.*seed=6"):
        generate(GenerateConfig(task="lift", robot="panda", episodes=1, seed=6, output=tmp_path / "x.hdf5",
                                continue_from=straight), show_progress=False)
    with pytest.raises(ValueError, match="robot='panda'.*robot='iiwa'"):
        generate(GenerateConfig(task="lift", robot="iiwa", episodes=1, seed=5, output=tmp_path / "x.hdf5",
                                continue_from=straight), show_progress=False)
    with pytest.raises(ValueError, match="is --output itself"):
        GenerateConfig(task="lift", robot="panda", seed=5, output=straight, continue_from=straight)
    partial_path(tmp_path / "z.hdf5").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="unfinished run"):
        GenerateConfig(task="lift", robot="panda", seed=5, output=tmp_path / "y.hdf5", continue_from=tmp_path / "z.hdf5")
    assert not (tmp_path / "x.hdf5").exists() and not partial_path(tmp_path / "x.hdf5").exists()


def test_cli_generate_with_two_workers_matches_one(tmp_path, lift_file):
    out = tmp_path / "w2.hdf5"
    proc = subprocess.run(
        [sys.executable, "-m", "lerobot_precise_labels.cli", "generate", "--task=lift", "--robot=iiwa",
         "--episodes=2", "--seed=3", f"--output={out}", "--workers=2"],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and summary["success_rate"] > 0
    for da, db in zip(_demo_arrays(lift_file), _demo_arrays(out), strict=False):
        np.testing.assert_array_equal(da["actions"], db["actions"])


def test_cli_reports_bad_task_clearly(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "lerobot_precise_labels.cli", "generate", "--task=coffee_d9", f"--output={tmp_path}/x.hdf5"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode != 0 and "unknown task 'coffee_d9'" in proc.stderr


def test_model_file_is_the_attempts_own_scene(lift_file):
    """Hard resets re-sample Lift's cube size: each demo's model_file must hold its own cube."""
    from lerobot_precise_labels.conversion.scene_sync import recorded_geom_sizes
    from lerobot_precise_labels.sim.episode import reseed_scene
    from lerobot_precise_labels.sim.factory import make_env_from_args

    with h5py.File(lift_file, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        demos = [(int(f["data"][d].attrs["scene_seed"]), f["data"][d].attrs["model_file"]) for d in demo_names(f)]
    env = make_env_from_args({**env_args, "env_kwargs": {**env_args["env_kwargs"], "has_offscreen_renderer": False}})
    sizes = []
    for scene_seed, model_xml in demos:
        reseed_scene(env, scene_seed)
        env.hard_reset = True
        env.reset()
        recorded = recorded_geom_sizes(model_xml)["cube_g0"]
        np.testing.assert_allclose(env.sim.model.geom_size[env.sim.model.geom_name2id("cube_g0")], recorded, atol=1e-7)  # XML keeps ~7 digits
        sizes.append(recorded)
    assert not np.allclose(sizes[0], sizes[1]), "two attempts drew the same cube: the check proves nothing"
    env.close()
