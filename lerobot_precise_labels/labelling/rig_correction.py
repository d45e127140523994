"""`label`'s rig correction before tracking: self-calibration on a sample of the dataset's frames
(labelling/self_calibration.py) and, with ``self_calibration.anchor_root``, the world anchor from
a recording of the robot holding the tool, checked before any tracking."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from lerobot_precise_labels.contract import STATE_KEY, STATE_NAMES, feature_names, read_sidecar
from lerobot_precise_labels.labelling.dataset_io import SimulatedRig, episode_rows, open_dataset, seen_through
from lerobot_precise_labels.labelling.episode import LabellerConfig, LabellingError, dataset_camera_frames
from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
from lerobot_precise_labels.labelling.self_calibration import anchored, self_calibrate, world_anchor

SELF_CALIBRATION_RUN_FRAMES = 30  # consecutive frames per sampled run: the tracker follows the tool within a run


def self_calibration_sample(episode_frames: list[int], max_frames: int) -> list[tuple[int, range]]:
    """Runs of consecutive frames spread evenly over the episodes and over each episode's length."""
    runs = max(1, max_frames // SELF_CALIBRATION_RUN_FRAMES)
    out = []
    for k in range(runs):
        e = (k * len(episode_frames)) // runs
        length = min(SELF_CALIBRATION_RUN_FRAMES, episode_frames[e])
        where = ((k + 0.5) * 0.6180339887) % 1.0  # golden-ratio offsets: runs cover every phase of the task
        start = int((episode_frames[e] - length) * where)
        out.append((e, range(start, start + length)))
    return out


def calibrate_from_tool(dataset, labeller: LabellerConfig, episode_frames: list[int],
                        show_progress: bool = True, anchor=None, sensor: SimulatedRig | None = None) -> dict:
    """Self-calibration (labelling/self_calibration.py) on a sample of the dataset's frames;
    ``anchor``: the checked ``self_calibration.anchor_root`` dataset (opened here when not given);
    ``sensor``: see :func:`label_dataset`."""
    from tqdm import tqdm

    from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras

    cams = list(dataset_cameras(dataset.meta.features))
    anchor_ds = anchor
    if anchor_ds is None and labeller.self_calibration.anchor_root is not None:
        anchor_ds = anchor_dataset(dataset, labeller)
    sample = self_calibration_sample(episode_frames, labeller.self_calibration.max_frames)
    frames, stored = [], None
    with tqdm(total=sum(len(r) for _, r in sample), desc="self-calibration: read frames", unit="frame",
              disable=not show_progress) as bar:
        for e, rows in sample:
            for views in seen_through(dataset_camera_frames(dataset, e, rows), sensor, e):
                stored = stored or [v.camera_to_world for v in views]
                frames.append(views)
                bar.update()
            frames.append(None)  # a break between runs
    model = panda_gripper_model(labeller.model_spacing_m)
    result = self_calibrate(frames, model, labeller.colour_range(),
                            erode_px=labeller.erode_px, tracker=labeller.tracker, points=labeller.points,
                            cfg=labeller.self_calibration,
                            show_progress=show_progress)
    if anchor_ds is not None:
        anchor = _world_anchor(anchor_ds, labeller, model, result.corrections, show_progress, sensor)
        result = replace(result, corrections=anchored(result.corrections, anchor),
                         anchor=anchor.to_record(labeller.self_calibration.anchor_root))
    return result.to_record(stored, cams)


# the anchor recording's per-frame sensor noise: streams of their own, apart from the labelled
# dataset's episodes (a simulated rig's per-camera errors depend on the camera only: the same rig)
ANCHOR_NOISE_STREAM = 1_000_000


def _anchor_where(labeller: LabellerConfig) -> str:
    return f"--labeller.self_calibration.anchor_root={labeller.self_calibration.anchor_root}"


def anchor_dataset(dataset, labeller: LabellerConfig):
    """``self_calibration.anchor_root`` opened and checked before any tracking: a recording of the
    robot holding the tool (its state is the robot's), on the same cameras and stored calibration."""
    from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras

    root = Path(labeller.self_calibration.anchor_root)
    where = _anchor_where(labeller)
    if not (root / "meta" / "info.json").exists():
        raise LabellingError(f"{where}: not a LeRobot dataset (no meta/info.json)")
    try:
        anchor, sidecar = open_dataset(root)
    except LabellingError as e:
        raise LabellingError(f"{where}: {e}") from e
    if sidecar.role == "hd" or sidecar.labelled:
        raise LabellingError(f"{where}: its {STATE_KEY} is {'an estimate' if sidecar.labelled else 'not measured'} "
                             f"(role {sidecar.role!r}{', labelled' if sidecar.labelled else ''}); the anchor needs a "
                             "recording with the robot holding the tool, whose state is the robot's kinematics")
    names = feature_names(anchor.meta.features.get(STATE_KEY) or {})
    joints = labeller.self_calibration.anchor_robot
    if joints is not None:
        shape = tuple((anchor.meta.features.get(STATE_KEY) or {}).get("shape", ()))
        if len(shape) != 1 or shape[0] < 7:
            raise LabellingError(f"{where}: {STATE_KEY} has shape {shape}; with --labeller.self_calibration."
                                 f"anchor_robot={joints} it must hold the robot's 7 arm joints first (rad)")
    elif names != list(STATE_NAMES):
        raise LabellingError(f"{where}: {STATE_KEY} is named {names}, expected the tool pose {STATE_NAMES} "
                             "(position, 6D rotation, opening) in the rig's world frame, or the robot's joints "
                             "with --labeller.self_calibration.anchor_robot=<robot>")
    ours, theirs = dataset_cameras(dataset.meta.features), dataset_cameras(anchor.meta.features)
    if list(ours) != list(theirs):  # per-camera corrections go by position
        raise LabellingError(f"{where}: cameras {list(theirs)}, the labelled dataset has {list(ours)}: "
                             "the anchor must be recorded on the same rig (the same cameras, in the same order)")
    for cam, (rgb, _) in ours.items():
        mine, other = dataset.meta.features[rgb]["info"]["calibration"], anchor.meta.features[rgb]["info"]["calibration"]
        for key in ("K", "camera_to_world"):
            if not np.allclose(np.asarray(mine.get(key)), np.asarray(other.get(key)), atol=1e-9):
                raise LabellingError(f"{where}: camera {cam!r} has another stored calibration ({key}) than the "
                                     "labelled dataset's; the anchor must be recorded on the same calibrated rig")
    return anchor


def _world_anchor(anchor, labeller: LabellerConfig, model, corrections, show_progress: bool,
                  sensor: SimulatedRig | None = None):
    """Track the tool in the anchor dataset (:func:`_anchor_dataset`) through the refined cameras
    and fit the world motion onto the robot's tool poses (self_calibration.world_anchor)."""
    from tqdm import tqdm

    from lerobot_precise_labels.geometry import pose_matrices

    table = anchor.hf_dataset.with_format("numpy")
    to_poses = pose_matrices
    if labeller.self_calibration.anchor_robot is not None:
        # the robot's kinematics: the one labelling step that needs the simulator's robot model
        from lerobot_precise_labels.sim.robot_check import ForwardKinematics

        fk = ForwardKinematics(labeller.self_calibration.anchor_robot, read_sidecar(anchor.root).task)
        to_poses = fk.tool_poses
    counts = [len(episode_rows(anchor, e)) for e in range(anchor.meta.total_episodes)]
    sample = self_calibration_sample(counts, labeller.self_calibration.anchor_max_frames)
    frames, poses = [], []
    with tqdm(total=sum(len(r) for _, r in sample), desc="self-calibration: anchor", unit="frame",
              disable=not show_progress) as bar:
        for e, rows in sample:
            first = episode_rows(anchor, e).start
            state = np.asarray(table[first + rows.start:first + rows.stop][STATE_KEY], dtype=np.float64)
            seen = seen_through(dataset_camera_frames(anchor, e, rows), sensor, ANCHOR_NOISE_STREAM + e)
            for views, T in zip(seen, to_poses(state), strict=True):
                frames.append(views)
                poses.append(T)
                bar.update()
            frames.append(None)
            poses.append(None)
    try:
        return world_anchor(frames, poses, model, labeller.colour_range(), corrections, erode_px=labeller.erode_px,
                            tracker=labeller.tracker, points=labeller.points, cfg=labeller.self_calibration)
    except ValueError as e:
        raise LabellingError(f"{_anchor_where(labeller)}: {e}") from e
