"""A dataset recorded the way `lerobot-record` stores RealSense cameras (LeRobot's own API and
`hw_to_dataset_features` naming, no calibration), with lens distortion in its images:
`calibrate` attaches the rig's calibration from OpenCV, ROS camera_info and inline files, and
`label` reads it, undistorts, and recovers the tool's true poses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lerobot_precise_labels.labelling.episode import LabellerConfig, dataset_camera_frames, label_episode
from lerobot_precise_labels.labelling.rig_calibration import (
    CalibrateConfig,
    CalibrationError,
    calibrate,
    read_rig_calibration,
)
from lerobot_precise_labels.sim.rig_model import distort_image

# strong barrel distortion (a typical RealSense colour lens is ~-0.05 to 0.15)
K1 = -0.3


@pytest.fixture(scope="module")
def recorded(lift_td_hd, tmp_path_factory):
    """Episode 0 of the small HD dataset, re-recorded as lerobot-record would store it."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.feature_utils import hw_to_dataset_features

    src = LeRobotDataset("local/src", root=lift_td_hd["hd"], depth_output_unit="m")
    frames = list(dataset_camera_frames(src, 0))
    truth = np.asarray(src.hf_dataset.with_format("numpy")["audit.true_state"][: len(frames)])
    names = [k.split(".", 2)[2] for k in src.meta.features if k.startswith("observation.depth.")]
    h, w = frames[0][0].depth_m.shape
    hw = {**{n: (h, w, 3) for n in names}, **{f"{n}_depth": (h, w, 1) for n in names}}
    features = hw_to_dataset_features(hw, "observation", use_video=True)
    features["observation.state"] = {"dtype": "float32", "shape": (1,), "names": ["unused"]}
    d = tmp_path_factory.mktemp("recorded")
    ds = LeRobotDataset.create(repo_id="local/recorded", fps=20, features=features, root=d / "recorded",
                               use_videos=True)
    for views in frames:
        frame = {"task": "lift", "observation.state": np.zeros(1, np.float32)}
        for n, v in zip(names, views, strict=False):
            frame[f"observation.images.{n}"] = distort_image(v.rgb, v.K, K1)
            frame[f"observation.images.{n}_depth"] = distort_image(v.depth_m.astype(np.float32), v.K, K1)[..., None]
        ds.add_frame(frame)
    ds.save_episode()
    ds.finalize()
    # the rig's calibration, one camera per supported format
    cal = d / "cal"
    cal.mkdir()
    spec = {}
    for i, (n, v) in enumerate(zip(names, frames[0], strict=False)):
        if i == 0:  # ROS camera_info + a 4x4 extrinsic in a text file
            import yaml

            (cal / f"{n}.yaml").write_text(yaml.safe_dump({
                "image_width": w, "image_height": h, "camera_name": n, "distortion_model": "plumb_bob",
                "camera_matrix": {"rows": 3, "cols": 3, "data": v.K.ravel().tolist()},
                "distortion_coefficients": {"rows": 1, "cols": 5, "data": [K1, 0.0, 0.0, 0.0, 0.0]}}))
            np.savetxt(cal / f"{n}_extrinsic.txt", v.camera_to_world)
            spec[n] = {"intrinsics": f"{n}.yaml", "extrinsic": f"{n}_extrinsic.txt"}
        elif i == 1:  # OpenCV FileStorage YAML
            import cv2

            fs = cv2.FileStorage(str(cal / f"{n}_opencv.yaml"), cv2.FILE_STORAGE_WRITE)
            fs.write("image_width", w)
            fs.write("image_height", h)
            fs.write("camera_matrix", v.K)
            fs.write("distortion_coefficients", np.array([[K1, 0.0, 0.0, 0.0, 0.0]]))
            fs.release()
            spec[n] = {"intrinsics": f"{n}_opencv.yaml", "camera_to_world": v.camera_to_world.tolist()}
        else:  # inline
            spec[n] = {"K": v.K.tolist(), "distortion": [K1, 0, 0, 0], "camera_to_world": v.camera_to_world.tolist(),
                       "width": w, "height": h}
    rig = cal / "rig.yaml"
    import yaml

    rig.write_text(yaml.safe_dump({"cameras": spec}))
    return d / "recorded", rig, truth, names


def _labels(root, **kw):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/recorded", root=root, depth_output_unit="m")
    return label_episode(dataset_camera_frames(ds, 0), LabellerConfig(**kw))


def test_recorded_dataset_is_calibrated_then_labelled(recorded):
    root, rig, truth, names = recorded
    with pytest.raises(Exception, match="has no calibration; attach it with"):
        _labels(root)
    result = calibrate(CalibrateConfig(root=root, calibration=rig))
    assert result["calibrated"] == sorted(names) and result["distortion"] == sorted(names)
    info = json.loads((root / "meta" / "info.json").read_text())
    for n in names:
        for key in (f"observation.images.{n}", f"observation.images.{n}_depth"):
            assert info["features"][key]["info"]["calibration"]["distortion"][0] == pytest.approx(K1)
    assert info["features"][f"observation.images.{names[0]}_depth"]["info"]["is_depth_map"] is True
    labels = _labels(root)
    pos_mm = np.linalg.norm(labels.state[:, :3] - truth[:, :3], axis=1) * 1000
    # measured: 0.13 mm median; the first 2 of 30 frames flagged (the tool enters the views)
    assert labels.flagged.mean() <= 0.1 and np.median(pos_mm[~labels.flagged]) < 1.0, np.median(pos_mm)
    # undistortion really runs: the views label reads differ from the stored (distorted) frames
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/recorded", root=root, depth_output_unit="m")
    views = next(dataset_camera_frames(ds, 0, [0]))
    stored = ds[0][f"observation.images.{names[0]}"].permute(1, 2, 0).numpy() * 255.0
    assert np.abs(views[0].rgb.astype(np.float64) - stored).max() > 20
    # (measured: without undistortion the labels were as good, 0.07 mm median: the tool sits
    # near every camera's optical axis, where this distortion moves it by a fraction of a pixel)


    # the `label` command on the recorded dataset (no action, no audit columns, a robot state of
    # another shape), then `eval-labels` without ground truth: the labeller's own quality report
    from lerobot_precise_labels.labelling.evaluate import EvalLabelsConfig, eval_labels
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset

    out = root.parent / "recorded_labelled"
    cfg = LabelConfig(input_root=root, output_root=out)
    label_dataset(cfg, show_progress=False)
    # the user's config is resolved into a new one, not changed
    assert cfg.labeller.self_calibration.enabled is None and cfg.labeller.tool_rgba is None
    # a recording without ground truth is self-calibrated by default (the sidecar keeps the result)
    labelling = json.loads((out / "meta" / "precise_labels.json").read_text())["labelling"]
    assert labelling["labeller"]["self_calibration"]["enabled"] is True and "self_calibration" in labelling
    labelled = LeRobotDataset("local/recorded_labelled", root=out)
    state = np.asarray(labelled.hf_dataset.with_format("numpy")["observation.state"])
    assert state.shape == (len(truth), 10)
    assert np.median(np.linalg.norm(state[:, :3] - truth[:, :3], axis=1)) * 1000 < 1.0
    report = eval_labels(EvalLabelsConfig(root=out, figures_dir=root.parent / "fig"))
    assert report["ground_truth"] is False and report["frames"] == len(truth)
    # measured: RMS distance 1.65 mm median (points to a model sampled every 2 mm), 2 entry frames flagged
    assert report["flagged_frames"] <= 3 and report["fit_rmse_mm"]["median"] < 2.5, report
    assert report["suspect_frames"] == [], report["suspect_frames"]  # clean depth: nothing suspect
    assert 0 < report["smoother_moved_position_mm"]["median"] < 0.5, report["smoother_moved_position_mm"]
    assert (root.parent / "fig" / "label_quality.png").stat().st_size > 10_000
    assert (root.parent / "fig" / "label_overlays.png").stat().st_size > 10_000


def test_bad_calibrations_are_refused_naming_camera_and_file(recorded, tmp_path):
    import yaml

    root, rig, _, names = recorded
    spec = yaml.safe_load(rig.read_text())["cameras"]
    inline = spec[names[-1]]
    before = (root / "meta" / "info.json").read_text()

    def write(cams):
        p = tmp_path / "bad.yaml"
        p.write_text(yaml.safe_dump({"cameras": cams}))
        return p

    with pytest.raises(CalibrationError, match=r"cameras \['ceiling'\] are not in"):
        calibrate(CalibrateConfig(root=root, calibration=write({"ceiling": inline})))
    with pytest.raises(CalibrationError, match=f"camera '{names[-1]}' is calibrated at 64x"):
        calibrate(CalibrateConfig(root=root, calibration=write({names[-1]: {**inline, "height": 64}})))
    sheared = np.array(inline["camera_to_world"])
    sheared[0, 1] += 0.1
    with pytest.raises(CalibrationError, match="not a rigid transform"):
        read_rig_calibration(write({names[-1]: {**inline, "camera_to_world": sheared.tolist()}}))
    with pytest.raises(CalibrationError, match="no such calibration file"):
        read_rig_calibration(tmp_path / "missing.yaml")
    K = np.array(inline["K"], dtype=float)
    for bad, says in ((("K", 0, 0), "nan"), (("K", 0, 2), "inf"), (("camera_to_world", 0, 3), "nan")):
        key, i, j = bad
        m = np.array(inline[key], dtype=float)
        m[i, j] = float(says)
        path = write({names[-1]: {**inline, key: m.tolist()}})
        with pytest.raises(CalibrationError, match=rf"bad.yaml.*{names[-1]}.*{key} has non-finite entries"):
            calibrate(CalibrateConfig(root=root, calibration=path))
    off = K.copy()
    off[0, 2] = inline["width"] + 5
    with pytest.raises(CalibrationError, match=r"principal point \(cx, cy\) = \(\d+, [\d.]+\) px lies outside"):
        calibrate(CalibrateConfig(root=root, calibration=write({names[-1]: {**inline, "K": off.tolist()}})))
    assert (root / "meta" / "info.json").read_text() == before  # nothing half-written
