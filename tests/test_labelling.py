"""Labelling accuracy on a real converted episode (Lift, iiwa, default 256 px rig).

The episode is cut to its first 80 frames: the gripper opens, approaches, descends and
closes on the cube, so pose, opening and both gripper commands are exercised. The thresholds
are set just above what the labeller achieves, so they fail when labels degrade.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from test_convert import _shorten

from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
from lerobot_precise_labels.geometry import matrix_from_rot6d, rotation_angle_deg
from lerobot_precise_labels.labelling.episode import (
    LabellerConfig,
    LabellingError,
    colour_report,
    dataset_camera_frames,
    gripper_commands,
    label_episode,
)
from lerobot_precise_labels.labelling.rules import GripperLeads, NextPoseConfig
from lerobot_precise_labels.sim.generate import GenerateConfig, generate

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
    labels = label_episode(frames, LabellerConfig(action=NextPoseConfig(frames=1)))
    pos, rot, opening = _errors(labels.state, truth)
    ok = ~labels.flagged
    assert ok.mean() >= 0.95
    # the targets on clean depth: position <= 1 / 3 mm, rotation <= 0.5 / 1.5 deg
    # (median / p95), opening median <= 1 mm; measured here ~0.03 mm, ~0.02 deg, ~0.1 mm
    assert np.median(pos[ok]) <= 1.0 and np.percentile(pos[ok], 95) <= 3.0, (np.median(pos), np.percentile(pos, 95))
    assert np.median(rot[ok]) <= 0.5 and np.percentile(rot[ok], 95) <= 1.5, (np.median(rot), np.percentile(rot, 95))
    assert np.median(opening[ok]) <= 1.0 and np.percentile(opening[ok], 95) <= 3.0, np.median(opening)
    assert pos[ok].max() < 5.0, "an unflagged frame is badly wrong"
    # with the paper's rule the action is the next frame's estimated pose
    np.testing.assert_array_equal(labels.action[:-1, :9], labels.state[1:, :9])
    # the symmetric half-turn is resolved to the ground truth's convention (180 deg otherwise)
    assert rot.max() < 5.0
    agreement = np.mean(np.sign(labels.action[:, 9]) == np.sign(commanded[:, 9]))
    assert agreement >= 0.95, agreement


def test_labels_survive_depth_noise(episode):
    """Range-dependent noise (~1 mm at 1 m), dropped and flying pixels: median <= 3 mm (issue target)."""
    from lerobot_precise_labels.sim.rig_model import RigModelConfig

    _, frames, truth, commanded = episode
    labels = label_episode(map(RigModelConfig(sensor="white", seed=1).degrader(0), frames), LabellerConfig())
    pos, rot, opening = _errors(labels.state, truth)
    assert labels.flagged.mean() <= 0.1
    # the default action rule differentiates the trajectory: on noisy labels its setpoints must
    # stay as smooth as the commands a demonstrator really sent (bounded jerk: third difference)
    # and close to them
    def jerk_mm(a):
        return np.abs(np.diff(a[:, :3], n=3, axis=0)).max(axis=1) * 1000

    jerk, jerk_cmd = jerk_mm(labels.action), jerk_mm(commanded)
    setpoint_mm = np.linalg.norm(labels.action[:, :3] - commanded[:, :3], axis=1) * 1000
    # measured: jerk p95 0.78 (commanded 1.41), max 3.6 (commanded 2.0) mm/frame^3; setpoints
    # 1.6 mm median / 4.8 mm p95 from the commanded ones
    assert np.percentile(jerk, 95) <= 1.5 * np.percentile(jerk_cmd, 95), (jerk, jerk_cmd)
    assert jerk.max() <= 3.0 * jerk_cmd.max(), (jerk.max(), jerk_cmd.max())
    assert np.median(setpoint_mm) <= 2.5 and np.percentile(setpoint_mm, 95) <= 7.0, setpoint_mm
    assert np.median(pos) <= 3.0 and np.median(rot) <= 1.0 and np.median(opening) <= 2.0
    # the noise was really applied: the fit is measurably worse than on clean depth
    # (the tracker's own estimates: the temporal smoother averages white noise away)
    clean = label_episode(frames[:20], LabellerConfig())
    clean_pos, _, _ = _errors(clean.raw_state, truth[:20])
    raw_pos, _, _ = _errors(labels.raw_state, truth)
    assert np.median(raw_pos[:20]) > 2.0 * np.median(clean_pos)
    assert np.median(labels.rmse_m[:20]) > np.median(clean.rmse_m)


def test_tracking_survives_half_occlusion(episode):
    """Frames 30-45: an occluder (grey band) hides the half of the tool on the image's left in
    every camera. Tracking must carry on or recover without help once the tool is back."""
    from dataclasses import replace

    _, frames, truth, _ = episode
    occluded = []
    for t, views in enumerate(frames):
        if 30 <= t < 45:
            new_views = []
            for v in views:
                rgb = v.rgb.copy()
                tool = LabellerConfig().colour_range().contains(rgb)
                cols = np.flatnonzero(tool.any(axis=0))
                if len(cols):
                    rgb[:, : (cols.min() + cols.max()) // 2] = 128  # grey: not the tool's colour
                new_views.append(replace(v, rgb=rgb))
            views = new_views
        occluded.append(views)
    labels = label_episode(occluded, LabellerConfig())
    pos, rot, _ = _errors(labels.state, truth)
    after = slice(47, None)
    assert np.median(pos[after]) <= 1.0 and rot[after].max() < 5.0
    during = slice(30, 45)
    ok = ~labels.flagged[during]
    assert np.all(pos[during][ok] < 10.0), "a frame under occlusion is badly wrong without a flag"


def test_tracking_recovers_after_a_jump(episode):
    _, frames, truth, _ = episode
    order = list(range(0, 20)) + list(range(60, FRAMES))  # the tool jumps 40 frames ahead
    labels = label_episode([frames[i] for i in order], LabellerConfig())
    pos, rot, _ = _errors(labels.state, truth[order])
    after = slice(21, None)
    assert np.median(pos[after]) <= 1.0 and rot[after].max() < 5.0


def test_absent_colour_fails_clearly(episode):
    _, frames, _, _ = episode
    with pytest.raises(LabellingError, match=r"episode 0: the tool was never found.*rgba=\(0\.0, 0\.0, 1\.0"):
        label_episode(frames[:3], LabellerConfig(tool_rgba=(0.0, 0.0, 1.0, 1.0)), episode_name="episode 0")


def test_dataset_without_depth_or_millimetre_read_back_is_refused(episode):
    ds, _, _, _ = episode
    mm = LeRobotDataset(ds.repo_id, root=ds.root)  # default millimetre read-back
    with pytest.raises(LabellingError, match="depth_output_unit='m'"):
        next(dataset_camera_frames(mm, 0))


def _close_hold_release():
    """Openings and commands shaped as robosuite's Panda gripper moves (measured, GripperLeads):
    close commanded at frame 10, the fingers move from 11 at ~6 mm/frame onto a 40 mm object,
    release commanded at 40, the grip creeps 0.2 mm/frame for 4 frames, then opens."""
    o = np.concatenate([np.full(11, 0.080), np.linspace(0.080, 0.040, 8)[1:], np.full(23, 0.040),
                        0.040 + 0.0002 * np.arange(1, 5), np.linspace(0.0408, 0.080, 8)[1:], np.full(9, 0.080)])
    t = np.arange(len(o))
    return o, np.where((t >= 10) & (t < 40), 1.0, -1.0)


def test_gripper_command_rule():
    o, commanded = _close_hold_release()
    cmd = gripper_commands(o)  # default leads: 1 frame closing, 5 opening
    np.testing.assert_array_equal(cmd, commanded)
    # one lead for both directions (the former rule, 2 frames) is early on the close and late on the release
    wrong = np.flatnonzero(gripper_commands(o, GripperLeads(2, 2)) != commanded)
    assert list(wrong) == [9, 40, 41, 42]
    # an episode that ends while the fingers open: the motion last seen goes on
    np.testing.assert_array_equal(gripper_commands(o[:47]), commanded[:47])
    # the command is a state: a grip released only to 60 mm, then still, stays open; an episode
    # that starts short of fully open and still starts closed (holding)
    part = np.concatenate([o[:47], np.full(20, o[46])])
    assert o[46] < 0.06 and (gripper_commands(part)[40:] == -1).all()
    assert (gripper_commands(np.concatenate([np.full(10, 0.04), o[40:]]))[:10] == 1).all()


def test_a_creeping_estimate_of_a_held_grip_is_not_a_release():
    """Threading, clean depth: the estimated opening of a held needle crept 12.5 -> 15.8 mm over
    ten frames after the grasp. Without the travel test the rule read that as a release and held
    "open" to the end (the replay dropped the needle); with it the grip stays closed, and the
    real release, later, still reads where it is commanded."""
    # as _close_hold_release, with an 80-frame hold: close commanded at 10, release at 97
    o = np.concatenate([np.full(11, 0.080), np.linspace(0.080, 0.040, 8)[1:], np.full(80, 0.040),
                        0.040 + 0.0002 * np.arange(1, 5), np.linspace(0.0408, 0.080, 8)[1:], np.full(9, 0.080)])
    t = np.arange(len(o))
    commanded = np.where((t >= 10) & (t < 97), 1.0, -1.0)
    np.testing.assert_array_equal(gripper_commands(o), commanded)
    creep = o.copy()
    creep[19:29] += np.linspace(0.0, 0.0033, 10)  # the estimate creeps up 3.3 mm while held
    creep[29:101] += 0.0033
    creep[101:] = np.maximum(creep[101:], creep[100])  # the release from there, as before
    np.testing.assert_array_equal(gripper_commands(creep), commanded)
    wrong = np.flatnonzero(gripper_commands(creep, travel_m=0.0) != commanded)
    assert wrong[0] < 25 and list(wrong) == list(range(wrong[0], 97)), wrong  # "open" from the creep on
    with pytest.raises(ValueError, match="gripper_event_travel_m"):
        LabellerConfig(gripper_event_travel_m=-0.001)
    # records from before the test keep what made their labels: no travel test
    old = {k: v for k, v in LabellerConfig().to_record().items() if k != "gripper_event_travel_m"}
    assert LabellerConfig.from_record(old).gripper_event_travel_m == 0.0


def test_gripper_command_rule_reads_fingers_not_depth_noise():
    """Opening noise of a real rig (0.5 mm, heavy-tailed; or wandering over several frames)
    must not read as finger motion."""
    from scipy.ndimage import uniform_filter1d

    from lerobot_precise_labels.labelling.episode import _window_change, motion_noise_m

    o, commanded = _close_hold_release()
    o, commanded = np.concatenate([o, np.full(40, 0.080)]), np.concatenate([commanded, np.full(40, -1.0)])
    assert (gripper_commands(o) == commanded).all()
    assert motion_noise_m(_window_change(o, 5)[0]) == 0.0
    # white noise of 0.5 mm: a 5-frame change spreads by sqrt(2) x 0.5 mm
    white = o + np.random.default_rng(0).normal(0, 5e-4, len(o))
    assert 0.0005 < motion_noise_m(_window_change(white, 5)[0]) < 0.0009
    new, unfiltered = {"white": [], "wandering": []}, {"white": [], "wandering": []}
    for seed in range(5):
        rng = np.random.default_rng(seed)
        noisy = {"white": o + rng.standard_t(3, size=len(o)) * 0.0005,
                 # correlated over ~6 frames, as a real sensor's depth noise is: ~0.9 mm std
                 "wandering": o + uniform_filter1d(rng.normal(size=len(o)), 6) * 0.0025}
        for kind, x in noisy.items():
            new[kind].append((gripper_commands(x) == commanded).mean())
            unfiltered[kind].append((gripper_commands(x, smoothing_frames=1, noise_multiple=0.0) == commanded).mean())
    for kind in new:
        assert np.mean(new[kind]) >= 0.985 and min(new[kind]) >= 0.97, (kind, new[kind])
        assert np.mean(unfiltered[kind]) < 0.95, (kind, unfiltered[kind])
    truth = commanded
    # on clean openings the filter changes nothing
    np.testing.assert_array_equal(gripper_commands(o, smoothing_frames=1, noise_multiple=0.0), truth)
    with pytest.raises(ValueError, match="odd"):
        LabellerConfig(opening_smoothing_frames=4)
    assert LabellerConfig.from_record({**LabellerConfig().to_record(), "opening_smoothing_frames": 7}) \
        .opening_smoothing_frames == 7


def test_label_command_writes_a_labelled_dataset_and_resumes(episode, tmp_path):
    import json
    import subprocess
    import sys

    ds, _, truth, _ = episode
    out = tmp_path / "labelled"
    cmd = [sys.executable, "-m", "lerobot_precise_labels.cli", "label", f"--input_root={ds.root}",
           f"--output_root={out}", "--repo_id=local/labelled"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["frames"] == FRAMES and summary["episodes"] == 1
    labelled = LeRobotDataset("local/labelled", root=out)
    feats = labelled.meta.features
    for key in ("label.fitness", "label.rmse_m", "label.num_points", "label.reinitialised", "label.flagged",
                "label.raw_state"):
        assert key in feats
    item = labelled[40]
    assert int(item["audit.state_source"]) == 2
    pos_mm = np.linalg.norm(item["observation.state"].numpy()[:3] - truth[40, :3]) * 1000
    assert pos_mm < 1.0
    # statistics describe the new labels, not the placeholders
    mean = np.asarray(labelled.meta.stats["observation.state"]["mean"])
    np.testing.assert_allclose(mean[:3], truth[:, :3].mean(axis=0), atol=1e-3)
    sidecar = json.loads((out / "meta" / "precise_labels.json").read_text())
    assert sidecar["labelled"] is True and "labelling" in sidecar
    assert json.loads((out / "meta" / "label_summary.json").read_text())[0]["frames"] == FRAMES

    # eval-labels reads it back and draws its figures
    ev = subprocess.run([sys.executable, "-m", "lerobot_precise_labels.cli", "eval-labels", f"--root={out}", "--json=true",
                         f"--figures_dir={tmp_path / 'fig'}"], capture_output=True, text=True, timeout=600)
    assert ev.returncode == 0, ev.stderr[-2000:]
    report = json.loads(ev.stdout.strip().splitlines()[-1])
    assert report["position_error_mm"]["median"] < 1.0 and report["gripper_command_agreement"] >= 0.95
    assert (tmp_path / "fig" / "label_errors.png").stat().st_size > 10_000
    assert (tmp_path / "fig" / "label_overlays.png").stat().st_size > 10_000

    # an existing output is refused; a dataset without depth is refused before anything is written
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode != 0 and "exists" in again.stderr

    # another action rule from the same tracked poses (--poses_from): state and quality columns
    # are copied, only the actions follow the new rule; other tracking settings are refused
    from lerobot_precise_labels.labelling.smoothing import PoseSmoothingConfig
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset

    np1 = tmp_path / "next_pose_1"
    label_dataset(LabelConfig(input_root=ds.root, output_root=np1, poses_from=out,
                              labeller=LabellerConfig(action=NextPoseConfig(frames=1))), show_progress=False)
    a = labelled.hf_dataset.with_format("numpy")[:]
    b = LeRobotDataset("local/np1", root=np1).hf_dataset.with_format("numpy")[:]
    for key in ("observation.state", "label.fitness", "label.flagged", "label.num_points"):
        np.testing.assert_array_equal(np.asarray(b[key]), np.asarray(a[key]), err_msg=key)
    state, action = np.asarray(b["observation.state"]), np.asarray(b["action"])
    np.testing.assert_allclose(action[:-1, :3], state[1:, :3], atol=1e-6)  # the pose one frame later
    assert np.abs(np.asarray(a["action"])[:, :3] - action[:, :3]).max() > 1e-3  # the default rule differs
    record = json.loads((np1 / "meta" / "precise_labels.json").read_text())["labelling"]
    assert record["poses_from"] == str(out.resolve()) and record["action_rule"]["type"] == "next_pose"
    # without the smoothers: the state is the raw track (the tracker's poses as they were)
    raw = tmp_path / "raw"
    label_dataset(LabelConfig(input_root=ds.root, output_root=raw, poses_from=out,
                              labeller=LabellerConfig(opening_smoothing_frames=1,
                                                      pose_smoothing=PoseSmoothingConfig(window_frames=1))),
                  show_progress=False)
    raw_state = np.asarray(LeRobotDataset("local/raw", root=raw).hf_dataset.with_format("numpy")[:]["observation.state"])
    np.testing.assert_allclose(raw_state, np.asarray(a["label.raw_state"]), atol=1e-6)
    smoothing_mm = np.linalg.norm(raw_state[:, :3] - state[:, :3], axis=1) * 1000
    assert 0 < np.median(smoothing_mm) < 0.2, np.median(smoothing_mm)  # clean depth: the smoother barely moves it
    with pytest.raises(LabellingError, match=r"--labeller\.erode_px=0 \(this run: 2\)"):
        label_dataset(LabelConfig(input_root=ds.root, output_root=tmp_path / "x", poses_from=out,
                                  labeller=LabellerConfig(erode_px=2)), show_progress=False)
    assert not (tmp_path / "x").exists() and not (tmp_path / "x.partial").exists()


def test_tracker_settings_are_nested_records_and_validated():
    """The tracker's settings round-trip as nested records; the flat records of datasets labelled
    before the nested configs read back to the same values; nonsense is refused by name."""
    from lerobot_precise_labels.labelling.tracker import (
        AxesAcquisition,
        FitResult,
        GlobalRegistration,
        IcpCriteria,
        NormalsSearch,
        TrackerConfig,
    )

    cfg = TrackerConfig()
    record = json.loads(json.dumps(cfg.to_record()))
    assert set(record) >= {"icp", "opening", "axes", "global_registration"} and record["icp"]["max_iterations"] == 30
    assert TrackerConfig.from_record(record) == cfg
    assert TrackerConfig.from_record({**record, "axes": {**record["axes"], "enabled": False}}).axes.enabled is False
    flat = {"icp_max_correspondence_m": 0.008, "icp_max_iterations": 30, "icp_max_points": 2000,
            "opening_damping": 1e-3, "huber_m": 0.0005, "min_finger_points": 20, "opening_truncation_m": 0.005,
            "min_tool_points": 60, "fitness_min": 0.9, "rmse_max_m": 0.003, "grid_cell_m": 0.001,
            "global_voxel_m": 0.005, "ransac_iterations": 100000, "seed": 0}
    # the values a flat record states are kept (RANSAC's cap was 100,000 then); what it does not
    # state takes today's defaults
    assert TrackerConfig.from_record(flat) == TrackerConfig(
        global_registration=GlobalRegistration(ransac_iterations=100000))
    assert TrackerConfig.from_record({**flat, "icp_max_iterations": 12}).icp.max_iterations == 12
    # records before the neighbourhoods were objects state them as four flat fields
    glob = {k: v for k, v in record["global_registration"].items() if k not in ("normals", "features")}
    older = {**record, "global_registration": {**glob, "normal_radius_voxels": 3.0, "normal_max_nn": 20,
                                               "feature_radius_voxels": 6.0, "feature_max_nn": 80}}
    g = TrackerConfig.from_record(older).global_registration
    assert (g.normals.radius_voxels, g.normals.max_nn, g.features.radius_voxels, g.features.max_nn) == (3.0, 20, 6.0, 80)
    assert record["global_registration"]["normals"] == {"radius_voxels": 2.0, "max_nn": 30}
    with pytest.raises(ValueError, match=r"radius_voxels must be > 0 and max_nn >= 1, got 2.0, 0"):
        NormalsSearch(max_nn=0)
    with pytest.raises(ValueError, match=r"--labeller\.tracker\.fitness_min must be in \(0, 1\], got 1.5"):
        TrackerConfig(fitness_min=1.5)
    with pytest.raises(ValueError, match=r"icp\.max_points"):
        IcpCriteria(max_points=3)
    with pytest.raises(ValueError, match=r"--labeller\.tracker\.axes\.openings_m must be one or more openings"):
        AxesAcquisition(openings_m=(0.0, 0.2))
    a, b = FitResult(np.eye(4), 0.02, 0.95, 0.001), FitResult(np.eye(4), 0.02, 0.95, 0.002)
    assert a.better_than(b) and not b.better_than(a) and a.better_than(None)


def test_tool_point_settings_are_labeller_fields():
    """Depth range, workspace box and cluster are recorded labeller settings; a record from before
    they were fields reads back to the values that were fixed then; nonsense is refused."""
    from lerobot_precise_labels.labelling.observe import ToolPointsConfig

    cfg = LabellerConfig(points=ToolPointsConfig(depth_max_m=1.5, workspace_min_m=[-0.5, -0.5, 0.75]))
    record = json.loads(json.dumps(cfg.to_record()))
    assert record["points"]["depth_max_m"] == 1.5 and record["points"]["workspace_min_m"] == [-0.5, -0.5, 0.75]
    back = LabellerConfig.from_record(record)
    assert back.points == cfg.points and back.points.workspace_min_m == (-0.5, -0.5, 0.75)
    old = {k: v for k, v in json.loads(json.dumps(LabellerConfig().to_record())).items() if k != "points"}
    assert LabellerConfig.from_record(old).points == ToolPointsConfig(depth_min_m=0.1, depth_max_m=2.99)
    with pytest.raises(ValueError, match="depth_min_m < depth_max_m"):
        ToolPointsConfig(depth_min_m=2.0, depth_max_m=1.0)
    with pytest.raises(ValueError, match="workspace_min_m must be below workspace_max_m"):
        ToolPointsConfig(workspace_min_m=(0, 0, 2.0))
    with pytest.raises(ValueError, match=r"--labeller.tool_rgba must be 4 numbers in \[0, 1\].*got \[255, 0, 0, 1\]"):
        LabellerConfig(tool_rgba=(255, 0, 0, 1))
    with pytest.raises(ValueError, match=r"--labeller.hue_tolerance_deg must be in \(0, 180\], got -5"):
        LabellerConfig(hue_tolerance_deg=-5)
    with pytest.raises(ValueError, match=r"--labeller.min_saturation must be in \[0, 1\]"):
        LabellerConfig(min_saturation=1.5)


def test_next_pose_rule_uses_the_pose_k_frames_later():
    from lerobot_precise_labels.geometry import rot6d_from_matrix
    from lerobot_precise_labels.labelling.episode import labels_from_ground_truth
    from lerobot_precise_labels.labelling.rules import NextPoseConfig

    T = 12
    true = np.zeros((T, 10), dtype=np.float32)
    true[:, 0] = np.linspace(0.0, 0.11, T)  # moving along x
    true[:, 3:9] = rot6d_from_matrix(np.eye(3)[None].repeat(T, 0))
    true[:, 9] = 0.08
    for k in (1, 4):
        labels = labels_from_ground_truth(true, LabellerConfig(action=NextPoseConfig(frames=k)))
        np.testing.assert_allclose(labels.action[: T - k, :9], true[k:, :9], atol=1e-6)
        np.testing.assert_allclose(labels.action[T - k :, :9], np.repeat(true[-1:, :9], k, axis=0), atol=1e-6)
        np.testing.assert_allclose(labels.state, true, atol=1e-6)


def _relative_poses(Ts):
    """Camera-to-camera poses: free of the world-frame choice that self-calibration cannot observe."""
    return [np.linalg.inv(Ts[0]) @ T for T in Ts[1:]]


def test_self_calibration_removes_a_calibration_error(episode):
    """A 1.5 mm / 0.15 deg error per camera (a good checkerboard calibration): self-calibration
    from the tool's own frames moves every camera back, and the labels follow."""
    from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
    from lerobot_precise_labels.labelling.self_calibration import (
        SelfCalibrationConfig,
        apply_corrections,
        self_calibrate,
    )
    from lerobot_precise_labels.sim.rig_model import CalibrationErrorConfig, RigDegrader, RigModelConfig

    _, frames, truth, _ = episode
    rig = RigModelConfig(calibration_error=CalibrationErrorConfig(translation_m=0.0015, rotation_deg=0.15), seed=2)
    cfg = LabellerConfig()
    degraded = [RigDegrader(rig)(v) for v in frames]
    before = label_episode(degraded, cfg).state
    result = self_calibrate(degraded, panda_gripper_model(cfg.model_spacing_m), cfg.colour_range(),
                            cfg=SelfCalibrationConfig(enabled=True, max_frames=len(frames), iterations=3))
    after = label_episode(degraded, cfg, corrections=result.corrections).state

    # What the tool shows is how the cameras sit relative to each other (below). A motion shared
    # by every camera is the choice of world frame, which it cannot see: the labels keep the
    # cameras' average calibration error as a constant offset, so they are compared after
    # removing each run's own median offset (the part a policy would see as motion that did
    # not happen), and the offset is bounded by the injected error
    def offset_free_mm(state):
        err = state[:, :3] - truth[:, :3]
        return np.linalg.norm(err - np.median(err, axis=0), axis=1) * 1000

    b, f = offset_free_mm(before), offset_free_mm(after)
    # measured: offset-free p95 0.31 -> 0.26 mm, absolute median 0.49 -> 0.84 mm (the average offset)
    assert np.percentile(f, 95) <= np.percentile(b, 95) + 0.05
    assert np.median(_errors(after, truth)[0]) < 2.0
    true_rel = _relative_poses([v.camera_to_world for v in frames[0]])
    stored_rel = _relative_poses([v.camera_to_world for v in degraded[0]])
    fixed_rel = _relative_poses([v.camera_to_world for v in apply_corrections(degraded[0], result.corrections)])
    for t, s, f in zip(true_rel, stored_rel, fixed_rel, strict=False):
        assert np.linalg.norm(f[:3, 3] - t[:3, 3]) < 0.5 * np.linalg.norm(s[:3, 3] - t[:3, 3])
        assert rotation_angle_deg(f[None, :3, :3], t[None, :3, :3])[0] < 0.5 * rotation_angle_deg(
            s[None, :3, :3], t[None, :3, :3])[0]
    record = result.to_record([v.camera_to_world for v in degraded[0]])
    # every camera was moved (its centre, or turned about it: 0.15 deg turns the tool's points
    # by ~2.6 mm at 1 m) by about the injected error, and now explains the tool far better
    # (measured: residual 0.37-1.42 mm -> 0.21-0.25 mm)
    for c in record["cameras"].values():
        assert (0.5 < c["moved_mm"] < 10) or (0.05 < c["rotated_deg"] < 1), c
        assert c["rms_after_mm"] < 0.7 * c["rms_before_mm"], c


def test_label_command_self_calibrates_once_and_records_it(lift_td_hd, tmp_path):
    """`label --labeller.self_calibration.enabled=true` on a rig with a calibration error: the
    refined calibration is stored with the dataset, and a resumed run reuses it."""
    import json

    from lerobot_precise_labels.contract import SIDECAR
    from lerobot_precise_labels.labelling.self_calibration import SelfCalibrationConfig
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset, plan_labelling
    from lerobot_precise_labels.sim.rig_model import CalibrationErrorConfig, RigModelConfig

    labeller = LabellerConfig(self_calibration=SelfCalibrationConfig(enabled=True, max_frames=60, iterations=2))
    sensor = RigModelConfig(calibration_error=CalibrationErrorConfig(translation_m=0.0015, rotation_deg=0.15))
    out = tmp_path / "selfcal"
    plan = plan_labelling(LabelConfig(input_root=lift_td_hd["hd"], output_root=out, labeller=labeller), sensor)
    saved = json.loads((out.with_name("selfcal.partial") / "self_calibration.json").read_text())
    assert plan.calibration == saved and saved["frames_used"] >= 40
    cams = saved["cameras"]
    assert len(cams) >= 3 and all(c["rms_after_mm"] < c["rms_before_mm"] for c in cams.values())
    assert all(c["moved_mm"] > 0.3 or c["rotated_deg"] > 0.03 for c in cams.values())
    # resume: the stored result is used as it is (not recomputed)
    (out.with_name("selfcal.partial") / "self_calibration.json").write_text(json.dumps({**saved, "frames_used": -1}))
    label_dataset(LabelConfig(input_root=lift_td_hd["hd"], output_root=out, labeller=labeller, resume=True),
                  show_progress=False, sensor=sensor)
    sidecar = json.loads((out / SIDECAR).read_text())
    assert sidecar["labelling"]["self_calibration"]["frames_used"] == -1
    # the simulated rig is provenance of the labels, not a labeller setting
    assert sidecar["labelling"]["simulated_sensor"] == sensor.to_record()
    assert "rig" not in sidecar["labelling"]["labeller"]
    assert sidecar["labelling"]["self_calibration"]["cameras"] == cams


def test_explicit_tool_colour_is_never_replaced(lift_td_hd, tmp_path):
    from lerobot_precise_labels.labelling.transform import LabelConfig, plan_labelling

    recorded = plan_labelling(LabelConfig(input_root=lift_td_hd["hd"], output_root=tmp_path / "a"))
    assert recorded.labeller.tool_rgba is not None  # the dataset's own paint
    from lerobot_precise_labels.labelling.colour_scan import ColourScanConfig

    blue = LabellerConfig(tool_rgba=(0.0, 0.0, 1.0, 1.0))  # a paint no lift scene has
    explicit = plan_labelling(LabelConfig(input_root=lift_td_hd["hd"], output_root=tmp_path / "b", labeller=blue,
                                          colour_scan=ColourScanConfig(episodes=0)))
    assert explicit.labeller.tool_rgba == (0.0, 0.0, 1.0, 1.0)
    assert tuple(explicit.sidecar.labelling["labeller"]["tool_rgba"]) == (0.0, 0.0, 1.0, 1.0)
    # with the scan before tracking (the default) that paint is refused, never replaced by the recorded one
    with pytest.raises(LabellingError, match=r"the tool's colour rgba=\(0\.0, 0\.0, 1\.0, 1\.0\) is in none of the 24 "
                                             r"frames sampled from episodes \[0, 1, 2\]"):
        plan_labelling(LabelConfig(input_root=lift_td_hd["hd"], output_root=tmp_path / "c", labeller=blue))


def test_axes_acquisition_finds_the_pose_without_ransac(episode):
    """The cheap re-initialisation (principal axes, then ICP) alone acquires the tool on every
    10th frame of the clip, within what tracking achieves; it refuses a box cloud of the
    gripper's size; and the RANSAC path still acquires when it is switched off."""
    from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
    from lerobot_precise_labels.labelling.observe import fuse_tool_points
    from lerobot_precise_labels.labelling.tracker import (
        AxesAcquisition,
        GripperTracker,
        TrackerConfig,
        invert,
    )

    _, frames, truth, _ = episode
    cfg = LabellerConfig()
    model = panda_gripper_model(cfg.model_spacing_m)
    axes_only = GripperTracker(model)  # axes_acquisition alone: no RANSAC behind it
    ransac_only = GripperTracker(model, TrackerConfig(axes=AxesAcquisition(enabled=False)))
    for t in range(0, FRAMES, 10):
        points = fuse_tool_points(frames[t], cfg.colour_range(), erode_px=cfg.erode_px, points=cfg.points)
        fit = axes_only.axes_acquisition(points)
        assert axes_only._good(fit), f"frame {t}: fitness {fit.fitness:.3f}, rmse {fit.rmse_m * 1000:.2f} mm"
        world_from_tool = axes_only.resolve_symmetry(invert(fit.tool_from_world))
        # one frame's acquisition, before any tracking: 0.29 mm at most on 26 lift and square
        # frames (RANSAC's path: 0.33)
        assert np.linalg.norm(world_from_tool[:3, 3] - truth[t, :3]) < 0.5e-3, f"frame {t}"
        assert abs(fit.opening_m - truth[t, 9]) < 1e-3, f"frame {t}"
        if t == 0:
            assert ransac_only.axes_acquisition(points) is None
            est = ransac_only.update(points)
            assert not est.flagged and est.reinitialised
            assert np.linalg.norm(est.world_from_tool[:3, 3] - truth[t, :3]) < 1e-3
    rng = np.random.default_rng(0)
    box = rng.uniform(-0.5, 0.5, (4000, 3)) * [0.2, 0.06, 0.1]
    face = rng.integers(0, 3, 4000)
    box[np.arange(4000), face] = np.sign(box[np.arange(4000), face]) * np.array([0.1, 0.03, 0.05])[face]
    fit = axes_only.axes_acquisition(box + [0.0, 0.0, 1.0])
    assert not axes_only._good(fit), f"a box passed: fitness {fit.fitness:.3f}, rmse {fit.rmse_m * 1000:.2f} mm"


def test_another_object_of_the_tool_colour_is_flagged_not_labelled(episode):
    """The lift cube's red given as the tool colour: the cube fits inside the gripper model
    (fitness near 1), so without the identity check every frame is a confident wrong label; with
    it, no frame is trusted and the run says why."""
    from lerobot_precise_labels.labelling.identity import DepthAgreementConfig, IdentityCheckConfig

    _, frames, truth, _ = episode
    red = (1.0, 0.0, 0.0, 1.0)
    # both checks of the fit off (the depth agreement, from the same projection, flags some of these fits too)
    unchecked = label_episode(frames[:12], LabellerConfig(tool_rgba=red, identity=IdentityCheckConfig(enabled=False),
                                                          depth_agreement=DepthAgreementConfig(enabled=False)))
    pos, _, _ = _errors(unchecked.state, truth[:12])
    assert (~unchecked.flagged).sum() >= 10 and np.median(pos[~unchecked.flagged]) > 50.0  # the defect
    with pytest.raises(LabellingError, match=r"episode 0: what has the tool's colour rgba=\(1\.0, 0\.0, 0\.0, 1\.0\) "
                                             r"is not the gripper: in 12 of 12 frames"):
        label_episode(frames[:12], LabellerConfig(tool_rgba=red), episode_name="episode 0")


def test_identity_check_passes_every_right_fit_under_depth_noise(episode):
    """The right colour under each simulated depth sensor: no right fit (< 5 mm) is flagged by
    the identity check, and every frame is right or flagged."""
    from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
    from lerobot_precise_labels.labelling.identity import IdentityCheckConfig, model_explained
    from lerobot_precise_labels.labelling.observe import fuse_tool_points
    from lerobot_precise_labels.labelling.tracker import GripperTracker
    from lerobot_precise_labels.sim.rig_model import RigDegrader, RigModelConfig

    _, frames, truth, _ = episode
    cfg = LabellerConfig()
    colour, check = cfg.colour_range(), IdentityCheckConfig()
    for sensor in ("structured_light", "tof"):
        degrade = RigDegrader(RigModelConfig(sensor=sensor))
        tracker = GripperTracker(panda_gripper_model(cfg.model_spacing_m), cfg.tracker)
        fractions = []
        for t in range(0, FRAMES, 4):
            views = degrade(frames[t])
            e = tracker.update(fuse_tool_points(views, colour, points=cfg.points))
            v = model_explained(views, colour, e.world_from_tool,
                                e.opening_m, tracker.model, check, (0.1, 2.99))
            err_mm = 1000 * np.linalg.norm(e.world_from_tool[:3, 3] - truth[t, :3])
            assert err_mm < 5.0 or e.flagged or not v.passes(check), (sensor, t, err_mm)
            if err_mm < 5.0:
                fractions.append(v.explained_fraction)
        assert len(fractions) >= 15 and min(fractions) > check.min_explained + 0.1, (sensor, min(fractions))


def test_a_tool_painted_like_the_cube_is_right_or_flagged_in_every_frame(tmp_path):
    """A real scene where the tool and the cube share one red: the static cube is a second
    object of the tool's colour beside the moving tool until the grasp joins them."""
    d = tmp_path
    full = d / "lift_red_full.hdf5"
    generate(GenerateConfig(task="lift", robot="iiwa", episodes=1, seed=0, output=full, tool_rgba=(1.0, 0.0, 0.0, 1.0)),
             show_progress=False)
    src = _shorten(full, d / "lift_red.hdf5", frames=FRAMES)
    convert(ConvertConfig(input=src, output_root=d / "hd", repo_id="local/red_hd", workers=2), show_progress=False)
    ds = LeRobotDataset("local/red_hd", root=d / "hd", depth_output_unit="m")
    truth = np.stack([ds[i]["audit.true_state"].numpy() for i in range(FRAMES)])
    labels = label_episode(list(dataset_camera_frames(ds, 0)), LabellerConfig(tool_rgba=(1.0, 0.0, 0.0, 1.0)))
    pos, rot, _ = _errors(labels.raw_state, truth)
    wrong = (pos > 5.0) | (rot > 5.0)
    assert not (wrong & ~labels.flagged).any(), f"frames {np.flatnonzero(wrong & ~labels.flagged)} wrong, unflagged"
    assert (~labels.flagged).sum() >= FRAMES // 2  # most frames are still labelled
    # and the episode says so: the cube is a second object of the tool's colour, seen before the grasp
    report = colour_report(labels)
    assert report.suspicious and len(report.frames) >= 10 and report.frames[0] < 10, report
    assert report.cameras and report.largest_voxels >= 60, report
    assert "a second object of the tool's colour" in report.text("episode 0") and "check-colour" in report.text("e")
    # and `label` says it before tracking, from 8 sampled frames: the cube before the grasp
    import contextlib
    import io

    from lerobot_precise_labels.labelling.transform import LabelConfig, plan_labelling

    said = io.StringIO()
    with contextlib.redirect_stderr(said):
        plan = plan_labelling(LabelConfig(input_root=d / "hd", output_root=d / "red_labelled",
                                          labeller=LabellerConfig(tool_rgba=(1.0, 0.0, 0.0, 1.0))))
    scan = plan.sidecar.labelling["colour_scan"]
    assert scan["suspicious_episodes"] == [0] and scan["episodes"][0]["second_object_frames"][0] == 0, scan
    assert "label: before tracking, the tool's colour rgba=(1.0, 0.0, 0.0, 1.0) is not the tool's alone: episode 0: " \
           "a second object of the tool's colour" in said.getvalue(), said.getvalue()
    assert not (d / "red_labelled").exists()  # planned only: nothing written where the dataset goes


def test_the_colour_scan_before_tracking_says_what_a_clean_still_or_absent_colour_shows(episode):
    """The scan `label` runs before tracking (sampled frames, segmented, not registered): a clean
    episode shows the tool alone and moving; the same views frozen over 10 s are called static;
    a colour that is nowhere is refused, naming the dataset, the colour and the frames sampled."""
    from lerobot_precise_labels.labelling.colour_scan import ColourScanConfig, scan_colour

    ds, frames, _, _ = episode
    cfg = ColourScanConfig(episodes=3, frames_per_episode=8)

    def views_of(_e, rows):
        return [frames[r] for r in rows]

    clean = scan_colour(views_of, [FRAMES], 20.0, LabellerConfig(), cfg, ["a", "b", "c", "d"])
    assert [e.episode for e in clean.episodes] == [0] and len(clean.episodes[0].frames) == 8
    assert clean.episodes[0].frames[0] == 0 and clean.episodes[0].frames[-1] == FRAMES - 1
    assert min(clean.episodes[0].tool_points) >= 60 and clean.warning() is None, clean.to_record()
    # 80 frames at 20 fps span 4 s: too short to call still views static; 200 frames (10 s) are not
    frozen = scan_colour(lambda _e, rows: [frames[0]] * len(rows), [FRAMES], 20.0, LabellerConfig(), cfg, [])
    assert not frozen.suspicious
    frozen = scan_colour(lambda _e, rows: [frames[0]] * len(rows), [200, 200], 20.0, LabellerConfig(), cfg, [])
    assert [e.episode for e in frozen.suspicious] == [0, 1]
    assert "stays within 1 cm over frames 0-199" in frozen.warning(), frozen.warning()
    with pytest.raises(LabellingError, match=r"^mydata: the tool's colour rgba=\(0\.0, 0\.0, 1\.0, 1\.0\) is in none "
                                             r"of the 8 frames sampled from episodes \[0\] \(at most \d+ points"):
        scan_colour(views_of, [FRAMES], 20.0, LabellerConfig(tool_rgba=(0.0, 0.0, 1.0, 1.0)), cfg, [], where="mydata")
    assert ColourScanConfig(episodes=3).sampled_episodes(10) == [0, 4, 9]
    assert ColourScanConfig(episodes=0).sampled_episodes(10) == []
    with pytest.raises(ValueError, match="--colour_scan"):
        ColourScanConfig(frames_per_episode=1)


def test_an_already_labelled_input_is_refused_before_any_work(lift_td_hd, tmp_path):
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset

    out = tmp_path / "again"
    with pytest.raises(LabellingError, match=r"hd_labelled: already labelled \(meta/precise_labels.json labelled=True, "
                                             r"columns label\.fitness.*--poses_from=.*hd_labelled"):
        label_dataset(LabelConfig(input_root=lift_td_hd["hd_labelled"], output_root=out), show_progress=False)
    assert not out.exists() and not out.with_name("again.partial").exists()


def test_a_camera_whose_depth_disagrees_is_named_and_its_frames_flagged(episode):
    """One camera's depth read 0.5% long (a factory depth-scale error; ~5 mm at its range): its
    median depth offset against the fits stands out, its frames are flagged, and the run names
    the camera and the fix. On the true depth no frame is flagged for it."""
    from dataclasses import asdict, replace

    from lerobot_precise_labels.labelling.identity import DepthAgreementConfig
    from lerobot_precise_labels.labelling.run_summary import (
        depth_disagreement,
        depth_disagreement_text,
        episode_summary,
    )
    from lerobot_precise_labels.labelling.surface_agreement import SurfaceAgreementConfig

    _, frames, truth, _ = episode
    clean = label_episode(frames[:40])
    assert clean.camera_depth_offset_m.shape == (40, len(frames[0]))
    assert not clean.depth_disagreement.any() and not clean.flagged.any()
    assert np.nanmax(np.abs(clean.camera_depth_offset_m)) < 0.0015  # measured 0.5 mm
    biased = [[replace(v, depth_m=v.depth_m * 1.005) if i == 1 else v for i, v in enumerate(views)]
              for views in frames[:40]]
    # the tool's depth agreement on its own here (the table's: the next test)
    no_table = SurfaceAgreementConfig(enabled=False)
    unchecked = label_episode(biased, LabellerConfig(depth_agreement=DepthAgreementConfig(enabled=False),
                                                     surface_agreement=no_table))
    median_mm = np.nanmedian(unchecked.camera_depth_offset_m, axis=0) * 1000
    assert median_mm[1] > 3.0 and np.all(np.abs(np.delete(median_mm, 1)) < 1.0), median_mm  # measured +4.2, < 0.6
    assert not unchecked.flagged.any()  # what the tracker alone says of it
    with pytest.raises(LabellingError, match=r"episode 0: the cameras disagree on the tool's depth .*camera 1 \+\d\.\d mm.*"
                                             r"--labeller.self_calibration.enabled=true"):
        label_episode(biased, LabellerConfig(), episode_name="episode 0")
    # a bound at that camera's median offset: the frames beyond it flagged (about half), the rest
    # labelled, and `label`'s summary names the camera
    bound_m = float(np.nanmedian(unchecked.camera_depth_offset_m[:, 1]))
    loose = label_episode(biased, LabellerConfig(depth_agreement=DepthAgreementConfig(max_camera_offset_m=bound_m),
                                                 surface_agreement=no_table))
    assert loose.depth_disagreement.any() and (loose.flagged == loose.depth_disagreement).all()
    names = ["a", "b", "c", "d"][:len(frames[0])]
    summary = episode_summary([asdict(loose)], names)
    assert summary[0]["camera_depth_offset_median_mm"]["b"] > 3.0
    assert summary[0]["depth_disagreement_frames"] == int(loose.depth_disagreement.sum())
    assert 10 <= loose.flagged.sum() <= 30, loose.flagged.sum()
    found = depth_disagreement(summary, 0.003)
    assert list(found) == ["b"] and "camera b's depth disagrees" in depth_disagreement_text(found)


def test_a_camera_that_puts_the_table_elsewhere_flags_its_episode_and_is_named(episode):
    """The table's plane, seen by every camera, is a check that does not need the tool: one
    camera's depth read 1% long puts its part of the table 5 mm off the others' plane,
    and every frame of the episode is flagged, with the tool's depth agreement off (a fit that
    hides the error, as when the cameras' errors shift the tool the same way). The numbers are
    kept as tracked: the flag marks them, it does not change them. On the true depth the cameras
    agree to a few hundredths of a millimetre and nothing is flagged."""
    from dataclasses import asdict, replace

    from lerobot_precise_labels.labelling.identity import DepthAgreementConfig
    from lerobot_precise_labels.labelling.run_summary import (
        episode_summary,
        surface_disagreement,
        surface_disagreement_text,
    )
    from lerobot_precise_labels.labelling.surface_agreement import SurfaceAgreementConfig

    _, frames, _, _ = episode
    clean = label_episode(frames[:60])
    assert clean.surface_offset_m.shape == (len(frames[0]),)
    assert np.nanmax(np.abs(clean.surface_offset_m)) < 0.0005, clean.surface_offset_m  # measured 0.01 mm
    assert not clean.surface_disagreement.any() and not clean.flagged.any()
    biased = [[replace(v, depth_m=v.depth_m * 1.01) if i == 1 else v for i, v in enumerate(views)]
              for views in frames[:60]]
    tool_only = DepthAgreementConfig(enabled=False)
    hidden = label_episode(biased, LabellerConfig(depth_agreement=tool_only,
                                                  surface_agreement=SurfaceAgreementConfig(enabled=False)))
    checked = label_episode(biased, LabellerConfig(depth_agreement=tool_only))
    off_mm = 1000 * checked.surface_offset_m
    assert abs(off_mm[1]) > 4.0 and abs(off_mm[1]) == np.nanmax(np.abs(off_mm)), off_mm  # 0.5%: 2.6 mm
    assert checked.surface_disagreement.all() and checked.flagged.all()
    assert not hidden.flagged.all()  # the tracker alone labels frames of it
    np.testing.assert_array_equal(checked.state, hidden.state)
    names = ["a", "b", "c", "d"][:len(frames[0])]
    summary = episode_summary([asdict(checked)], names)
    assert summary[0]["surface_disagreement"] == ["b"] and summary[0]["flagged_frames"] == 60
    found = surface_disagreement(summary)
    assert list(found) == ["b"]
    text = surface_disagreement_text(found, 0.003)
    assert "camera b puts the table" in text and "--labeller.self_calibration.enabled=true" in text
    # off, nothing is measured
    off = label_episode(frames[:10], LabellerConfig(surface_agreement=SurfaceAgreementConfig(enabled=False)))
    assert off.surface_offset_m.size == 0 and not off.surface_disagreement.any()


def test_cameras_whose_errors_shift_the_tool_alike_are_caught_by_the_table(episode):
    """A rig of realistic errors (sim/rig_model.py, seed 2: depth-scale biases 0.10, -0.49, 0.77
    and -0.57%, 1.5 mm / 0.15 deg extrinsic error per camera) moves the multi-view fit ~5 mm
    while no camera's depth disagrees with it by 3 mm: frames over 5 mm off go unflagged by the
    tool's own checks. The table shows the cameras apart, so every frame is right or flagged."""
    from lerobot_precise_labels.labelling.surface_agreement import SurfaceAgreementConfig
    from lerobot_precise_labels.sim.rig_model import CalibrationErrorConfig, RigModelConfig

    _, frames, truth, _ = episode
    rig = RigModelConfig(sensor="structured_light", scale_bias_std=0.005, seed=2,
                         calibration_error=CalibrationErrorConfig(translation_m=0.0015, rotation_deg=0.15))
    degrade = rig.degrader(stream=2)
    seen = [degrade(views) for views in frames[:60]]
    tool_checks_only = label_episode(seen, LabellerConfig(surface_agreement=SurfaceAgreementConfig(enabled=False)))
    pos_mm = _errors(tool_checks_only.state, truth[:60])[0]
    assert np.count_nonzero((pos_mm > 5.0) & ~tool_checks_only.flagged) >= 5, np.round(pos_mm)
    checked = label_episode(seen)
    assert np.nanmax(np.abs(checked.surface_offset_m)) > 0.003, checked.surface_offset_m  # measured 4.5 mm
    pos_mm = _errors(checked.state, truth[:60])[0]
    assert not np.any((pos_mm > 5.0) & ~checked.flagged)


def test_a_simulated_dataset_is_not_self_calibrated_by_default(lift_td_hd):
    """Self-calibration is on by default only for recordings without the simulator's ground truth
    (test_rig_calibration covers that side): a simulated dataset's labels keep its exact cameras."""
    sidecar = json.loads((lift_td_hd["hd_labelled"] / "meta" / "precise_labels.json").read_text())
    labelling = sidecar["labelling"]
    assert labelling["labeller"]["self_calibration"]["enabled"] is False and "self_calibration" not in labelling
    # the labelled dataset is named after its output root (input local/lift_hd, output .../hd_labelled)
    assert sidecar["repo_id"] == "local/hd_labelled", sidecar["repo_id"]


def test_the_label_command_with_the_default_rule_never_loads_the_simulator(lift_td_hd, tmp_path):
    """`label` on an HD dataset with the default rule (controller_inverse, gains from the contract,
    the gripper's meshes shipped as data) runs end to end with robosuite and MuJoCo never imported."""
    import subprocess
    import sys

    out = tmp_path / "labelled"
    code = ("import sys, json\nfrom lerobot_precise_labels.cli import main\n"
            f"try:\n    main(['label', '--input_root={lift_td_hd['hd']}', '--output_root={out}', '--workers=1'])\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "print('LOADED', json.dumps([m for m in ('robosuite', 'mujoco') if m in sys.modules]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    loaded = [line for line in proc.stdout.splitlines() if line.startswith("LOADED")]
    assert loaded == ["LOADED []"], proc.stdout[-2000:]
    labelled = json.loads((out / "meta" / "precise_labels.json").read_text())["labelling"]
    assert labelled["action_rule"]["type"] == "controller_inverse"


def test_label_checks_the_robot_when_asked_and_refuses_an_unknown_one(lift_td_hd, tmp_path):
    """`label --check_robot=panda` writes the robot's margins with the labels: the label.robot_*
    columns equal what the check computes from the labelled states, the verdicts are in the
    sidecar, and the result says how many episodes the robot can follow. An unknown robot is
    refused when the config is made, before any work."""
    from lerobot_precise_labels.contract import STATE_KEY
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset
    from lerobot_precise_labels.sim.robot_check import ROBOT_COLUMNS, RobotCheckConfig, check_states

    with pytest.raises(ValueError, match=r"--check_robot: unknown robot 'nao'; choose one of .*panda"):
        LabelConfig(input_root=lift_td_hd["hd"], output_root=tmp_path / "x", check_robot="nao")
    out = tmp_path / "checked"
    result = label_dataset(LabelConfig(input_root=lift_td_hd["hd"], output_root=out, check_robot="panda"),
                           show_progress=False)
    ds = LeRobotDataset("local/checked", root=out)
    for key in ROBOT_COLUMNS:
        assert key in ds.meta.features, key
    table = ds.hf_dataset.with_format("numpy")
    state = np.asarray(table[STATE_KEY], dtype=np.float64)
    episode = np.asarray(table["episode_index"]).reshape(-1)
    columns, record = check_states(state, episode, float(ds.meta.fps), "lift", RobotCheckConfig(robot="panda"))
    for key, values in columns.items():
        np.testing.assert_allclose(np.asarray(table[key]).reshape(-1), values.reshape(-1), rtol=1e-5, atol=1e-5,
                                   err_msg=key)
    sidecar = json.loads((out / "meta" / "precise_labels.json").read_text())
    assert sidecar["robot_check"]["verdicts"] == record["verdicts"]
    assert result["robot_check"]["episodes"] == ds.meta.total_episodes
    assert result["robot_check"]["feasible_episodes"] == record["feasible_episodes"]
    assert float(np.median(columns["label.robot_residual_mm"])) < 1.0  # lift's labels are in the Panda's reach


def test_the_shipped_gripper_meshes_are_robosuites():
    """The labeller's CAD file (labelling/assets/) equals what robosuite's PandaGripper compiles to."""
    from lerobot_precise_labels.labelling.gripper_model import load_gripper_mesh
    from lerobot_precise_labels.sim.gripper_cad import robosuite_gripper_mesh

    shipped, fresh = load_gripper_mesh(), robosuite_gripper_mesh()
    assert sorted(shipped) == sorted(fresh)
    for key, value in fresh.items():
        assert shipped[key].dtype == value.dtype and shipped[key].shape == value.shape, key
        np.testing.assert_array_equal(shipped[key], value, err_msg=key)
    assert len(shipped["hand_visual_faces"]) > 1000  # a mesh, not a placeholder


def test_a_clean_episode_shows_its_colour_nowhere_else_and_a_still_one_is_called_static(episode):
    """The tool's own colour, nothing else painted: no frame has a second object of it and the
    tracked cluster moves. The same views frozen on one frame for 5 s: the cluster never moves,
    and the report says so; the first 2 s of the episode, still as they may be, are too short to
    say it."""
    _, frames, _, _ = episode
    labels = label_episode(frames[:40])
    report = colour_report(labels)
    assert report.frames == [] and not report.static and not report.suspicious, report
    assert not colour_report(label_episode([frames[0]] * 40)).static
    assert labels.colour_elsewhere_voxels.shape == (40,) and labels.tool_voxels.min() > 50
    assert labels.colour_elsewhere_by_camera.shape == (40, len(frames[0]))
    still = colour_report(label_episode([frames[0]] * 100))
    assert still.static and still.suspicious and "never moved" in still.text("episode 0"), still
