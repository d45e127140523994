"""The world anchor: the one rigid motion of the whole rig that self-calibration cannot see,
fitted on a recording of the robot holding the painted tool (labelling/self_calibration.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lerobot_precise_labels.labelling.episode import LabellerConfig, LabellingError
from lerobot_precise_labels.labelling.self_calibration import SelfCalibrationConfig, anchor_correction
from lerobot_precise_labels.labelling.tracker import small_motion
from lerobot_precise_labels.sim.rig_model import CalibrationErrorConfig, RigModelConfig


def _poses(n: int, seed: int) -> np.ndarray:
    """Tool poses spread over a 40 cm workspace around (0, 0, 1) m, any orientation."""
    rng = np.random.default_rng(seed)
    return np.stack([small_motion(np.r_[rng.normal(0, 0.5, 3), rng.uniform(-0.2, 0.2, 3) + [0, 0, 1]])
                     for _ in range(n)])


def test_anchor_correction_recovers_the_rigs_motion_and_drops_wrong_frames():
    robot = _poses(60, seed=0)
    # the rig's common error: 1.5 mm and 0.27 deg, as the average of four 1.5 mm / 0.15 deg cameras can be
    C_true = small_motion(np.r_[np.radians([0.1, -0.15, 0.2]), [0.0012, -0.0004, 0.0007]])
    tracked = np.linalg.inv(C_true)[None] @ robot
    tracked[:, :3, 3] += np.random.default_rng(1).normal(0, 0.0003, (60, 3))  # 0.3 mm tracking noise
    tracked[5, :3, 3] += 0.01  # two wrong fits
    tracked[17, :3, 3] -= 0.02
    result = anchor_correction(tracked, robot)
    assert (result.frames_used, result.frames_rejected) == (58, 2)
    # at the tool (where the labels are), the fitted motion is the true one to under the per-frame
    # noise: measured 0.12 mm median (its 0.04 deg rotation error over the 40 cm workspace)
    at_tool = np.einsum("ij,njk->nik", result.correction, tracked)[:, :3, 3]
    truth = np.einsum("ij,njk->nik", C_true, tracked)[:, :3, 3]
    assert np.median(np.linalg.norm(at_tool - truth, axis=1)) < 2e-4
    assert result.error_before_mm["median"] > 2.0 and result.error_after_mm["median"] < 0.6
    moved_mm, turned_deg = result.moved_mm_deg
    assert 1.0 < moved_mm < 2.0 and 0.2 < turned_deg < 0.3
    with pytest.raises(ValueError, match=r"must both be \[N, 4, 4\]"):
        anchor_correction(tracked[:, :3], robot[:, :3])
    with pytest.raises(ValueError, match="at least 3"):
        anchor_correction(tracked[:2], robot[:2])


def test_anchor_needs_self_calibration():
    """An anchor is a step of self-calibration: an explicit enabled=false with one is refused, and
    the default (decided per dataset) becomes on."""
    with pytest.raises(ValueError, match="anchor_root is set but self_calibration.enabled is false"):
        SelfCalibrationConfig(anchor_root="runs/lift_td", enabled=False)
    assert SelfCalibrationConfig(anchor_root="runs/lift_td").enabled is True
    assert SelfCalibrationConfig().enabled is None


def _position_errors_mm(root) -> np.ndarray:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    table = LeRobotDataset("local/x", root=root).hf_dataset.with_format("numpy")
    return np.linalg.norm(np.asarray(table["observation.state"])[:, :3]
                          - np.asarray(table["audit.true_state"])[:, :3], axis=1) * 1000


def test_label_with_a_world_anchor_puts_the_labels_in_the_robots_frame(lift_td_hd, tmp_path):
    """A calibration error of 1.5 mm / 0.15 deg per camera, self-calibration, and the anchor
    fitted on the TD (Panda) recording of the same rig: the constant offset that
    self-calibration leaves goes, and the anchor is recorded with the dataset."""
    from lerobot_precise_labels.contract import SIDECAR
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset

    def labeller(**anchor) -> LabellerConfig:
        return LabellerConfig(self_calibration=SelfCalibrationConfig(enabled=True, max_frames=60, iterations=2, **anchor))

    rig = RigModelConfig(calibration_error=CalibrationErrorConfig(translation_m=0.0015, rotation_deg=0.15))
    plain, anchored = tmp_path / "selfcal", tmp_path / "anchored"
    label_dataset(LabelConfig(input_root=lift_td_hd["hd"], output_root=plain, labeller=labeller(), workers=2),
                  show_progress=False, sensor=rig)
    label_dataset(LabelConfig(input_root=lift_td_hd["hd"], output_root=anchored, workers=2,
                              labeller=labeller(anchor_root=str(lift_td_hd["td"]), anchor_max_frames=60)),
                  show_progress=False, sensor=rig)
    before, after = np.median(_position_errors_mm(plain)), np.median(_position_errors_mm(anchored))
    # measured (clean depth, 128 px): 0.65 -> 0.066 mm median position error
    assert after < 0.3 * before and after < 0.2, (before, after)
    record = json.loads((anchored / SIDECAR).read_text())["labelling"]["self_calibration"]["world_anchor"]
    assert record["root"] == str(lift_td_hd["td"]) and record["frames_used"] >= 40
    assert record["error_after_mm"]["median"] < record["error_before_mm"]["median"]
    assert "world_anchor" not in json.loads((plain / SIDECAR).read_text())["labelling"]["self_calibration"]


def test_an_anchor_that_is_not_the_robot_is_refused(lift_td_hd, tmp_path):
    from lerobot_precise_labels.labelling.transform import LabelConfig, plan_labelling

    for root, says in ((lift_td_hd["hd"], "role 'hd'"), (lift_td_hd["hd_labelled"], "an estimate"),
                       (tmp_path, "not a LeRobot dataset")):
        cfg = LabellerConfig(self_calibration=SelfCalibrationConfig(enabled=True, max_frames=30, iterations=1,
                                                                    anchor_root=str(root)))
        with pytest.raises(LabellingError, match=f"anchor_root={root}.*{says}"):
            plan_labelling(LabelConfig(input_root=lift_td_hd["hd"], output_root=tmp_path / "out", labeller=cfg))
        assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()  # nothing written


def _joint_state_recording(td_root, source_file, out):
    """The TD recording as lerobot-record stores a robot: observation.state is the arm's joint
    positions and the gripper (``joint1.pos`` ...), written with LeRobot's own dataset tools; the
    cameras and their stored calibration as recorded."""
    import h5py
    from lerobot.datasets.dataset_tools import add_features, remove_feature
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.contract import read_sidecar, write_sidecar
    from lerobot_precise_labels.io.robomimic_hdf5 import demo_order

    ds = LeRobotDataset("local/lift_td", root=td_root)
    table = ds.hf_dataset.with_format("numpy")
    source = np.asarray(table["audit.source_episode"]).reshape(-1)
    frame = np.asarray(table["frame_index"]).reshape(-1)
    with h5py.File(source_file) as f:
        names = demo_order(f["data"])
        arm = {i: f["data"][n]["obs/robot0_joint_pos"][:] for i, n in enumerate(names)}
        grip = {i: f["data"][n]["obs/robot0_gripper_qpos"][:, :1] for i, n in enumerate(names)}
    joints = np.stack([np.r_[arm[s][t], grip[s][t]] for s, t in zip(source, frame, strict=True)]).astype(np.float32)
    stripped = remove_feature(ds, ["observation.state"], output_dir=out.with_name(out.name + "_stage"),
                              repo_id="local/anchor_stage")
    names = [f"joint{i}.pos" for i in range(1, 8)] + ["gripper.pos"]
    add_features(stripped, {"observation.state": (joints, {"dtype": "float32", "shape": (8,), "names": names})},
                 output_dir=out, repo_id="local/anchor_joints")
    sidecar = read_sidecar(td_root)
    sidecar.repo_id = "local/anchor_joints"
    write_sidecar(out, sidecar)
    return out, joints, np.asarray(table["observation.state"], dtype=np.float64)


def test_an_anchor_recorded_as_joint_positions_gives_the_anchor_of_the_tool_poses(lift_td_hd, tmp_path):
    """The robot's joints through its forward kinematics are its tool poses, and the world anchor
    from a joint-state recording (lerobot-record's naming) corrects the cameras as the anchor from
    the true tool poses does: within 0.2 mm / 0.02 deg of each other."""
    from lerobot_precise_labels.geometry import matrix_from_rot6d, rotation_angle_deg
    from lerobot_precise_labels.labelling.transform import LabelConfig, plan_labelling
    from lerobot_precise_labels.sim.robot_check import ForwardKinematics

    anchor, joints, tool = _joint_state_recording(lift_td_hd["td"], lift_td_hd["td"].parent / "lift_panda.hdf5",
                                                  tmp_path / "anchor_joints")
    fk = ForwardKinematics("panda", "lift").tool_poses(joints)
    assert np.abs(fk[:, :3, 3] - tool[:, :3]).max() < 1e-5  # metres
    assert rotation_angle_deg(fk[:, :3, :3], matrix_from_rot6d(tool[:, 3:9])).max() < 1e-3

    rig = RigModelConfig(calibration_error=CalibrationErrorConfig(translation_m=0.0015, rotation_deg=0.15))
    corrected = {}
    for name, extra in (("pose", {"anchor_root": str(lift_td_hd["td"])}),
                        ("joints", {"anchor_root": str(anchor), "anchor_robot": "panda"})):
        labeller = LabellerConfig(self_calibration=SelfCalibrationConfig(
            enabled=True, max_frames=60, iterations=2, anchor_max_frames=60, **extra))
        plan = plan_labelling(LabelConfig(input_root=lift_td_hd["hd"], output_root=tmp_path / name, labeller=labeller),
                              rig)
        corrected[name] = plan.calibration
    a, b = corrected["pose"], corrected["joints"]
    assert a["world_anchor"]["frames_used"] >= 40 and b["world_anchor"]["frames_used"] == a["world_anchor"]["frames_used"]
    from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras

    features = json.loads((lift_td_hd["hd"] / "meta" / "info.json").read_text())["features"]
    for cam, (rgb, _) in dataset_cameras(features).items():
        stored = np.asarray(features[rgb]["info"]["calibration"]["camera_to_world"])
        Ta, Tb = (np.asarray(r["cameras"][cam]["world_correction"]) @ stored for r in (a, b))
        assert np.linalg.norm(Ta[:3, 3] - Tb[:3, 3]) * 1000 < 0.2, cam
        assert rotation_angle_deg(Ta[None, :3, :3], Tb[None, :3, :3])[0] < 0.02, cam
    with pytest.raises(LabellingError, match=r"is named \['joint1.pos'.*anchor_robot"):
        plan_labelling(LabelConfig(input_root=lift_td_hd["hd"], output_root=tmp_path / "wrong", labeller=LabellerConfig(
            self_calibration=SelfCalibrationConfig(enabled=True, anchor_root=str(anchor)))))
    with pytest.raises(ValueError, match="anchor_robot: no controller gains for robot 'kuka9'"):
        SelfCalibrationConfig(anchor_root=str(anchor), anchor_robot="kuka9")
