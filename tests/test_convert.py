"""`convert`: LeRobot v3 datasets with calibrated RGB-D, read back with LeRobotDataset.

Source files are made here: real `generate` runs, shortened to a few dozen frames (the
converter replays stored states, so a shortened demo is a valid demo), and re-labelled into
robomimic v1.5 and MimicGen layouts.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from _demo_files import shorten_demo_file  # noqa: E402  (tests/ helper)
from lerobot.datasets.dataset_tools import merge_datasets
from lerobot.datasets.depth_utils import dequantize_depth, quantize_depth
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from scipy.ndimage import binary_erosion

from lerobot_precise_labels.camera_geometry import backproject_depth
from lerobot_precise_labels.contract import SIDECAR, depth_key, read_calibration, rgb_key
from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
from lerobot_precise_labels.conversion.sources import ConversionInputError
from lerobot_precise_labels.geometry import rot6d_from_quat_xyzw, rot6d_from_rotvec
from lerobot_precise_labels.sim.cameras import (
    camera_to_world,
    intrinsic_matrix,
    render_geom_segmentation,
    render_rgbd,
)
from lerobot_precise_labels.sim.episode import reseed_scene
from lerobot_precise_labels.sim.factory import make_env_from_args
from lerobot_precise_labels.sim.generate import GenerateConfig, generate
from lerobot_precise_labels.sim.gripper_mesh import distance_to_gripper_surface_m
from lerobot_precise_labels.sim.ground_truth import gripper_geom_ids

SIZE_PX = 128
FRAMES = 24
_shorten = shorten_demo_file


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    d = tmp_path_factory.mktemp("convert_src")
    out = {}
    for robot in ("iiwa", "panda"):
        full = d / f"lift_{robot}_full.hdf5"
        generate(GenerateConfig(task="lift", robot=robot, episodes=2, seed=11, output=full,
                                reconstruction_size_px=SIZE_PX), show_progress=False)
        # frames 40.. include the gripper near the cube; keep the start (the replay needs no history)
        out[robot] = _shorten(full, d / f"lift_{robot}.hdf5")
        out[f"{robot}_full"] = full
    return out


@pytest.fixture(scope="module")
def datasets(sources, tmp_path_factory):
    d = tmp_path_factory.mktemp("convert_out")
    hd = convert(ConvertConfig(input=sources["iiwa"], output_root=d / "hd", repo_id="local/lift_hd", role="hd",
                               workers=2), show_progress=False)
    td = convert(ConvertConfig(input=sources["panda"], output_root=d / "td", repo_id="local/lift_td", role="td"),
                 show_progress=False)
    return {"hd": (d / "hd", hd), "td": (d / "td", td)}


def _load(root, repo_id):
    return LeRobotDataset(repo_id, root=root)


def _recorded_scene(path, demo):
    """The scene a generated demo was recorded in, rebuilt from its seed (object sizes included)."""
    with h5py.File(path, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        scene_seed = int(f["data"][demo].attrs["scene_seed"])
        states = f["data"][demo]["states"][()]
    env = make_env_from_args(env_args)
    reseed_scene(env, scene_seed)
    env.hard_reset = True
    env.reset()
    return env, states


def test_dataset_contract(datasets, sources):
    root, summary = datasets["hd"]
    ds = _load(root, "local/lift_hd")
    assert ds.num_episodes == 2 and ds.num_frames == 2 * FRAMES and ds.fps == 20
    assert ds.meta.robot_type == "panda_gripper"
    feats = ds.meta.features
    for cam in ("agentview", "wrist"):
        assert feats[rgb_key(cam)]["shape"] == (84, 84, 3) or list(feats[rgb_key(cam)]["shape"]) == [84, 84, 3]
    rig_cams = ["rig_front_left", "rig_front_right", "rig_back_left", "rig_back_right"]
    for cam in rig_cams:
        assert feats[depth_key(cam)]["info"]["is_depth_map"] is True
        assert list(feats[depth_key(cam)]["shape"]) == [SIZE_PX, SIZE_PX, 1]
        assert list(feats[rgb_key(cam)]["shape"]) == [SIZE_PX, SIZE_PX, 3]
    sidecar = json.loads((root / SIDECAR).read_text())
    assert sidecar["role"] == "hd" and sidecar["labelled"] is False and sidecar["task"] == "lift"
    assert set(summary["bytes_per_frame"]) >= {depth_key(c) for c in rig_cams}
    assert all(v > 0 for v in summary["bytes_per_frame"].values())

    with h5py.File(sources["iiwa"], "r") as f:
        g = f["data/demo_1"]
        pos, quat, opening, actions = (g[k][()] for k in ("obs/tool_pos_m", "obs/tool_quat_xyzw",
                                                          "obs/tool_opening_m", "actions"))
    item = ds[FRAMES + 7]  # episode 1, frame 7
    assert int(item["episode_index"]) == 1 and int(item["frame_index"]) == 7
    assert item["task"] == "Lift the red cube off the table."
    expected_state = np.concatenate([pos[7], rot6d_from_quat_xyzw(quat[7]), opening[7]])
    np.testing.assert_allclose(item["observation.state"].numpy(), expected_state, atol=1e-6)
    np.testing.assert_allclose(item["audit.true_state"].numpy(), expected_state, atol=1e-6)
    expected_action = np.concatenate([actions[7, :3], rot6d_from_rotvec(actions[7, 3:6]), actions[7, 6:]])
    np.testing.assert_allclose(item["action"].numpy(), expected_action, atol=1e-6)
    assert int(item["audit.embodiment"]) == 1 and int(item["audit.role"]) == 1
    assert int(item["audit.state_source"]) == 1 and int(item["audit.source_episode"]) == 1


def test_depth_and_calibration_round_trip(datasets, sources):
    root, _ = datasets["hd"]
    ds = LeRobotDataset("local/lift_hd", root=root, depth_output_unit="m")  # mm output is rounded to 1 mm
    env, states = _recorded_scene(sources["iiwa"], "demo_0")
    env.sim.set_state_from_flattened(states[5])
    env.sim.forward()
    item = ds[5]
    enc = ds.meta.features[depth_key("rig_front_left")]["info"]
    for cam in env.rig.reconstruction_camera_names:
        K, T = read_calibration(ds.meta.features, cam)
        np.testing.assert_allclose(K, intrinsic_matrix(env.sim, cam, SIZE_PX, SIZE_PX), atol=1e-8)
        np.testing.assert_allclose(T, camera_to_world(env.sim, cam), atol=1e-8)
        sim_depth_m = render_rgbd(env.sim, cam, SIZE_PX, SIZE_PX).depth_m
        back_m = item[depth_key(cam)].numpy()[0]
        # lossless codec: exactly LeRobot's own 12-bit quantise -> dequantise of the simulator's depth
        q = quantize_depth(sim_depth_m, depth_min=enc["video.depth_min"], depth_max=enc["video.depth_max"],
                           shift=enc["video.shift"], use_log=enc["video.use_log"])
        expected_m = np.asarray(dequantize_depth(q, depth_min=enc["video.depth_min"], depth_max=enc["video.depth_max"],
                                                 shift=enc["video.shift"], use_log=enc["video.use_log"],
                                                 output_unit="m")).reshape(back_m.shape)
        np.testing.assert_allclose(back_m, expected_m, atol=1e-6)
        # and within the quantiser's resolution of the truth where depth is in range
        in_range = (sim_depth_m > 0.1) & (sim_depth_m < 3.0)
        assert np.abs(back_m - sim_depth_m)[in_range].max() < 1.0e-3, cam
    env.close()


def test_gripper_geometry_from_read_back_depth(datasets, sources):
    root, _ = datasets["td"]
    ds = _load(root, "local/lift_td")
    env, states = _recorded_scene(sources["panda"], "demo_0")
    env.sim.set_state_from_flattened(states[FRAMES - 1])
    env.sim.forward()
    item = ds[FRAMES - 1]
    ids = np.array(sorted(gripper_geom_ids(env.sim)))
    for cam in env.rig.reconstruction_camera_names:
        K, T = read_calibration(ds.meta.features, cam)
        mask = binary_erosion(np.isin(render_geom_segmentation(env.sim, cam, SIZE_PX, SIZE_PX), ids))
        pts = backproject_depth(item[depth_key(cam)].numpy()[0] / 1000.0, K, T, mask)
        assert len(pts) > 30, cam
        d_mm = distance_to_gripper_surface_m(env.sim, pts) * 1000
        assert np.median(d_mm) < 0.5, (cam, float(np.median(d_mm)))  # the issue asks <= 2 mm
    env.close()


def test_td_and_hd_merge(datasets, tmp_path):
    hd = _load(datasets["hd"][0], "local/lift_hd")
    td = _load(datasets["td"][0], "local/lift_td")
    merged = merge_datasets([td, hd], output_repo_id="local/lift_mix", output_dir=tmp_path / "mix")
    assert merged.num_episodes == 4 and merged.num_frames == 4 * FRAMES
    back = LeRobotDataset("local/lift_mix", root=tmp_path / "mix")
    embodiment = [int(back[i * FRAMES]["audit.embodiment"]) for i in range(4)]
    assert embodiment == [0, 0, 1, 1]
    assert back.meta.features[depth_key("rig_back_left")]["info"]["calibration"]["mount"] == "world"


def test_lerobot_edit_dataset_info_reads_it(datasets):
    root, _ = datasets["td"]
    proc = subprocess.run([os.path.join(os.path.dirname(sys.executable), "lerobot-edit-dataset"),
                           "--repo_id=local/lift_td", f"--root={root}", "--operation.type=info"],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert proc.returncode == 0, proc.stderr[-1500:]
    out = proc.stdout + proc.stderr
    assert "Total episode: 2" in out and f"Total frame(Actual Count): {2 * FRAMES}" in out


def test_robomimic_and_mimicgen_layouts(sources, tmp_path):
    # robomimic v1.5 Lift recorded with robosuite's default (delta) controller on a Panda
    robomimic = _shorten(sources["panda"], tmp_path / "robomimic_lift.hdf5", demos=1, env_name="Lift",
                         env_version="1.5.1", env_kwargs_update={"robots": ["Panda"], "controller_configs": {
                             "type": "BASIC", "body_parts": {"right": {"type": "OSC_POSE", "input_type": "delta"}}}})
    summary = convert(ConvertConfig(input=robomimic, output_root=tmp_path / "rm", repo_id="local/rm", role="td",
                                    reconstruction_size_px=64), show_progress=False)
    ds = _load(tmp_path / "rm", "local/rm")
    assert summary["episodes"] == 1 and ds.meta.features[depth_key("rig_front_left")]["shape"][0] == 64
    assert json.loads((tmp_path / "rm" / SIDECAR).read_text())["action_kinds"] == ["next_pose"]
    a3, s4 = ds[3]["action"].numpy(), ds[4]["audit.true_state"].numpy()
    np.testing.assert_allclose(a3[:9], s4[:9], atol=1e-6)  # delta actions: target = pose reached at t+1

    # MimicGen Stack_D0: a 1.4-era file (unloadable model_file, no rig of ours, actions_abs, datagen_info)
    stack_full = tmp_path / "stack_full.hdf5"
    generate(GenerateConfig(task="stack", robot="panda", episodes=1, seed=2, output=stack_full,
                            reconstruction_size_px=64), show_progress=False)
    with h5py.File(stack_full, "r") as f:
        kwargs = json.loads(f["data"].attrs["env_args"])["env_kwargs"]
    mimicgen_kwargs = {k: v for k, v in kwargs.items() if k not in ("rig", "tool_rgba", "controller_configs")}
    mimicgen = _shorten(stack_full, tmp_path / "mimicgen_stack_d0.hdf5", demos=1, env_name="Stack_D0",
                        env_version="1.4.1", add_actions_abs=True)
    with h5py.File(mimicgen, "a") as f:
        args = json.loads(f["data"].attrs["env_args"])
        args["env_kwargs"] = {**mimicgen_kwargs, "robots": ["Panda"]}
        f["data"].attrs["env_args"] = json.dumps(args)
        f["data/demo_0"].attrs["model_file"] = "<mujoco model='base'><worldbody/></mujoco>"  # 1.4-era
        f["data/demo_0"].create_dataset("datagen_info/eef_pose", data=np.zeros((FRAMES, 4, 4)))
    summary = convert(ConvertConfig(input=mimicgen, output_root=tmp_path / "mg", repo_id="local/mg", role="td",
                                    reconstruction_size_px=64), show_progress=False)
    assert summary["task"] == "stack" and summary["robot"] == "panda" and summary["frames"] == FRAMES
    mg = _load(tmp_path / "mg", "local/mg")
    assert mg[0]["task"] == "Pick up the red cube and stack it on the green cube."
    assert json.loads((tmp_path / "mg" / SIDECAR).read_text())["action_kinds"] == ["absolute"]


def _bad(kind, src, dst):
    if kind == "not_hdf5":
        dst.write_bytes(b"this is not an HDF5 file\n" * 10)
        return dst, "not a readable HDF5 file"
    if kind == "truncated":
        data = src.read_bytes()
        dst.write_bytes(data[: len(data) // 3])
        return dst, "HDF5|truncated"
    _shorten(src, dst, demos=2)
    with h5py.File(dst, "a") as f:
        if kind == "unknown_env":
            args = json.loads(f["data"].attrs["env_args"])
            args["env_name"] = "Coffee_D9"
            f["data"].attrs["env_args"] = json.dumps(args)
            return dst, "unknown env name 'Coffee_D9'"
        g = f["data/demo_1"]
        if kind == "missing_states":
            del g["states"]
            return dst, "demo_1: missing 'states'"
        if kind == "wrong_dims":
            s = g["states"][()]
            del g["states"]
            g.create_dataset("states", data=s[:, :-3])
            return dst, rf"demo_1: states have {s.shape[1] - 3} columns, our scene expects 1 \+ nq \+ nv = {s.shape[1]}"
        if kind == "nan_states":
            s = g["states"][()]
            s[4, 2] = np.nan
            g["states"][...] = s
            return dst, "demo_1: non-finite state at frame 4, column 2"
        if kind == "empty_demo":
            for key in ("states", "actions"):
                shape = g[key].shape
                del g[key]
                g.create_dataset(key, shape=(0, shape[1]))
            g.attrs["num_samples"] = 0
            return dst, r"demo_1: empty demo"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["not_hdf5", "truncated", "unknown_env", "missing_states", "wrong_dims",
                                  "nan_states", "empty_demo"])
def test_bad_input_fails_clearly_and_leaves_nothing(kind, sources, tmp_path):
    path, message = _bad(kind, sources["iiwa_full"], tmp_path / f"{kind}.hdf5")
    out = tmp_path / "out"
    with pytest.raises(ConversionInputError, match=message) as e:
        convert(ConvertConfig(input=path, output_root=out, repo_id="local/bad"), show_progress=False)
    assert str(path) in str(e.value)
    assert not out.exists() and not (tmp_path / "out.partial").exists()


def test_interrupted_conversion_resumes(sources, tmp_path):
    src = _shorten(sources["iiwa_full"], tmp_path / "three.hdf5", frames=16)
    with h5py.File(src, "a") as f:  # a third demo: a copy of the first
        f.copy("data/demo_0", "data/demo_2")
    straight = convert(ConvertConfig(input=src, output_root=tmp_path / "straight", repo_id="local/s"),
                       show_progress=False)
    out = tmp_path / "resumed"
    cmd = [sys.executable, "-m", "lerobot_precise_labels.cli", "convert", f"--input={src}", f"--output_root={out}",
           "--repo_id=local/r"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    first_shard = tmp_path / "resumed.partial" / "episodes" / "episode_000000"
    deadline = time.time() + 300
    while not first_shard.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # interrupted after its first finished episode
    proc.wait()
    assert first_shard.exists() and not out.exists()
    with pytest.raises(FileExistsError, match="--resume"):
        convert(ConvertConfig(input=src, output_root=out, repo_id="local/r"), show_progress=False)
    resumed = convert(ConvertConfig(input=src, output_root=out, repo_id="local/r", resume=True), show_progress=False)
    assert resumed["frames"] == straight["frames"] == 48
    a, b = _load(tmp_path / "straight", "local/s"), _load(out, "local/r")
    for i in range(a.num_frames):
        np.testing.assert_array_equal(a[i]["observation.state"].numpy(), b[i]["observation.state"].numpy())
    np.testing.assert_array_equal(a[40][depth_key("rig_front_left")].numpy(), b[40][depth_key("rig_front_left")].numpy())
    assert not (tmp_path / "resumed.partial").exists()
    shutil.rmtree(out)
