"""Labelling accuracy and speed, reference pipeline vs ours, on the same episodes, as JSON.

    uv run python benchmarks/labeling.py [--tasks=lift,stack,square] [--episodes=1] [--size_px=256]

iiwa episodes are generated and converted in a temporary folder (default rig, clean depth),
every frame's views are decoded once, then each pipeline labels the same frames in this
process. Reported per pipeline: position (mm), rotation (deg) and opening (mm) errors as
median / p95 / max of the labels `label` writes (ours: after the temporal smoothers; the raw
tracker's errors under ``tracker_before_smoothing``), gripper-command agreement (ours only: the reference has no opening),
flagged frames, and tracking frames per second per core (segmentation + registration,
excluding video decoding: the timed loop runs pinned to one core with one OpenMP thread;
``--cores=2`` lets it use two). Ratios are ours / reference. A third
set of rows runs ours on the same frames seen through each rig model of ``--rigs``
(sim/rig_model.py: sensor presets, and the same with a calibration error per camera),
degraded outside the timed loop, with frames/s relative to the clean row. Our rows are timed
frame by frame in turn (frame i of every row, then frame i + 1), so that their frames/s ratios
are measured under the same load; the reference runs in a pass of its own.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flags import parse, quiet_libraries


def _stats(x):
    return {"median": round(float(np.median(x)), 4), "p95": round(float(np.percentile(x, 95)), 4),
            "max": round(float(np.max(x)), 4)}


@dataclass
class LabelingBenchConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    tasks: str = "lift,stack,square"  # comma-separated; one iiwa episode set per task
    episodes: int = 1  # iiwa episodes per task
    size_px: int = 256  # reconstruction camera size
    cores: int = 1  # cores the timed loop may use
    max_frames: int | None = None  # first frames of each episode only
    # rows of ours on degraded views: sensor presets (sim/rig_model.py), '+calibration'
    # adds the calibration error, '+selfcal' self-calibrates first, '+anchor' then fits the world
    # anchor on a robot-held recording (anchor_task); comma-separated
    rigs: str = "white,structured_light,stereo,tof,structured_light+calibration,structured_light+calibration+selfcal"
    calibration_error_mm: float = 1.5  # per camera, in the '+calibration' rows
    calibration_error_deg: float = 0.15
    # '+anchor' rows (after '+selfcal'): the world anchor is fitted on this many Panda episodes of
    # anchor_task (the robot holding the tool on the same rig; its state is its kinematics)
    anchor_task: str = "lift"
    anchor_episodes: int = 1


def main() -> None:
    a = parse(LabelingBenchConfig, quiet=False)
    # OpenMP threads of this process (Open3D): must be set before Open3D (or torch, which
    # quiet_libraries imports) is loaded
    os.environ["OMP_NUM_THREADS"] = str(a.cores)
    quiet_libraries()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
    from lerobot_precise_labels.geometry import matrix_from_rot6d, pose_matrices, rotation_angle_deg
    from lerobot_precise_labels.labelling.episode import (
        LabellerConfig,
        dataset_camera_frames,
        gripper_commands,
        labels_from_estimates,
    )
    from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
    from lerobot_precise_labels.labelling.observe import fuse_tool_points
    from lerobot_precise_labels.labelling.reference import ReferenceTracker
    from lerobot_precise_labels.labelling.tracker import GripperTracker
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    cfg = LabellerConfig()
    colour = cfg.colour_range()
    model = panda_gripper_model(cfg.model_spacing_m)
    episodes = []  # (frames, truth, commanded gripper)
    with tempfile.TemporaryDirectory() as tmp:
        for task in a.tasks.split(","):
            src = Path(tmp) / f"{task}.hdf5"
            generate(GenerateConfig(task=task, robot="iiwa", episodes=a.episodes, seed=0, output=src, workers=2,
                                    reconstruction_size_px=a.size_px), show_progress=False)
            convert(ConvertConfig(input=src, output_root=Path(tmp) / task, repo_id=f"bench/{task}", workers=2),
                    show_progress=False)
            ds = LeRobotDataset(f"bench/{task}", root=Path(tmp) / task, depth_output_unit="m")
            table = ds.hf_dataset.with_format("numpy")
            truth_all, cmd_all = np.asarray(table["audit.true_state"]), np.asarray(table["audit.commanded_action"])
            for e in range(ds.meta.total_episodes):
                lo, hi = int(ds.meta.episodes[e]["dataset_from_index"]), int(ds.meta.episodes[e]["dataset_to_index"])
                n = (hi - lo) if a.max_frames is None else min(hi - lo, a.max_frames)
                episodes.append((task, list(dataset_camera_frames(ds, e, range(n))), truth_all[lo:lo + n],
                                 cmd_all[lo:lo + n, 9]))

        anchor_views, anchor_poses = [], []  # per anchor episode: frames, robot tool poses [N, 4, 4]
        if any("anchor" in name.split("+") for name in a.rigs.split(",")):
            src = Path(tmp) / "anchor.hdf5"
            generate(GenerateConfig(task=a.anchor_task, robot="panda", episodes=a.anchor_episodes, seed=0, output=src,
                                    workers=2, reconstruction_size_px=a.size_px), show_progress=False)
            convert(ConvertConfig(input=src, output_root=Path(tmp) / "anchor", repo_id="bench/anchor", role="td",
                                  workers=2), show_progress=False)
            ds = LeRobotDataset("bench/anchor", root=Path(tmp) / "anchor", depth_output_unit="m")
            state = np.asarray(ds.hf_dataset.with_format("numpy")["observation.state"], dtype=np.float64)
            for e in range(ds.meta.total_episodes):
                lo, hi = int(ds.meta.episodes[e]["dataset_from_index"]), int(ds.meta.episodes[e]["dataset_to_index"])
                anchor_views.append(list(dataset_camera_frames(ds, e)))
                anchor_poses.append(pose_matrices(state[lo:hi]))

    from lerobot_precise_labels.labelling.rig_correction import ANCHOR_NOISE_STREAM, self_calibration_sample
    from lerobot_precise_labels.labelling.self_calibration import (
        SelfCalibrationConfig,
        anchored,
        apply_corrections,
        self_calibrate,
        world_anchor,
    )
    from lerobot_precise_labels.sim.rig_model import CalibrationErrorConfig, RigDegrader, RigModelConfig

    def fit_anchor(rig: RigModelConfig, corrections):
        """The world anchor on the anchor episodes, sampled and degraded as `label` does."""
        sc = SelfCalibrationConfig(enabled=True)
        frames_a, poses_a = [], []
        for e, rows in self_calibration_sample([len(v) for v in anchor_views], sc.anchor_max_frames):
            degrade = RigDegrader(rig, stream=ANCHOR_NOISE_STREAM + e)
            frames_a += [degrade(anchor_views[e][i]) for i in rows] + [None]
            poses_a += [anchor_poses[e][i] for i in rows] + [None]
        return world_anchor(frames_a, poses_a, model, colour, corrections, erode_px=cfg.erode_px,
                            tracker=cfg.tracker, points=cfg.points, cfg=sc)

    @dataclass
    class Row:
        """One row of the table: a tracker on the clean frames or on a rig model's. ``as_labels``:
        errors of the labels that `label` writes (labels_from_estimates: flagged frames filled,
        temporal smoothers, gripper rule); off for the paper-literal reference, whose raw
        per-frame estimates are its labels. Both report the raw tracker errors too."""

        make_tracker: Callable[[], object]  # a fresh tracker per episode
        rig: RigModelConfig | None = None
        selfcal: bool = False
        anchor: bool = False
        as_labels: bool = True

    def degraded_episode(row: Row, k: int):
        """Episode k's frames as the row's rig sees them, one at a time: a real rig's errors come
        with its frames, so they are drawn outside the timed loop. The same stream gives the same
        frames on every pass (the draws are made in frame order)."""
        if row.rig is None:
            yield from episodes[k][1]
            return
        degrade = RigDegrader(row.rig, stream=k)
        for v in episodes[k][1]:
            yield degrade(v)

    def calibrate(row: Row) -> dict:
        """Self-calibration once per rig (all episodes), as `label` does once per dataset."""
        out = {"corrections": None, "first_views": next(degraded_episode(row, 0))}
        if not row.selfcal:
            return out
        sample = self_calibration_sample([len(e[1]) for e in episodes], SelfCalibrationConfig().max_frames)
        wanted = {(e, i) for e, rows in sample for i in rows}
        kept = {(e, i): v for e in sorted({e for e, _ in sample})
                for i, v in enumerate(degraded_episode(row, e)) if (e, i) in wanted}
        frames_cal = []
        for e, rows in sample:  # runs in the sample's order, a None between runs (as `label`)
            frames_cal += [kept[e, i] for i in rows] + [None]
        t0 = time.perf_counter()
        result = self_calibrate(frames_cal, model, colour, tracker=cfg.tracker, points=cfg.points,
                                cfg=SelfCalibrationConfig(enabled=True))
        corrections = result.corrections
        if row.anchor:
            fitted = fit_anchor(row.rig, corrections)
            corrections = anchored(corrections, fitted)
            out["anchor_record"] = fitted.to_record()
        out.update(corrections=corrections, calib_s=time.perf_counter() - t0)
        return out

    def track(rows: dict[str, Row], calibrations: dict[str, dict]) -> dict[str, tuple[list, float]]:
        """Every row's estimates per episode and its tracking seconds (segmentation + registration).

        The rows are timed frame by frame in turn (frame i of every row, then frame i + 1): the
        rows' frames/s are then measured under the same load of the machine, so that their ratio
        is not at the mercy of what else the machine did while one row ran. Timed one row after
        another, three quiet runs of the same code gave structured_light / clean 0.81, 0.93 and
        0.74; interleaved, three runs back to back gave 0.836, 0.834 and 0.830, with every error
        the same to the last digit (docs/results/2026-12-17-labeling_speed.md)."""
        estimates = {name: [] for name in rows}
        seconds = dict.fromkeys(rows, 0.0)
        for k in range(len(episodes)):
            trackers = {name: row.make_tracker() for name, row in rows.items()}
            streams = {name: degraded_episode(row, k) for name, row in rows.items()}
            for name in rows:
                estimates[name].append([])
            names = list(rows)
            for i in range(len(episodes[k][1])):
                # every row's views of frame i drawn first, then the rows timed in an order that
                # rotates frame by frame: no row is always the one after the draws (cold caches)
                frame_views = {name: apply_corrections(next(streams[name]), calibrations[name]["corrections"])
                               for name in names}
                for name in names[i % len(names):] + names[:i % len(names)]:
                    views = frame_views[name]
                    t0 = time.perf_counter()
                    points = fuse_tool_points(views, colour, erode_px=cfg.erode_px, points=cfg.points)
                    estimates[name][k].append(trackers[name].update(points))
                    seconds[name] += time.perf_counter() - t0
        return {name: (estimates[name], seconds[name]) for name in rows}

    def summarise(row: Row, estimates: list, seconds: float, calibration: dict) -> dict:
        pos, rot, opn, agree, flagged, frames, iterations = [], [], [], [], 0, 0, []
        raw_pos, raw_rot, raw_opn = [], [], []
        bad_unflagged = 0
        for (_, _, truth, commanded), est in zip(episodes, estimates, strict=True):
            frames += len(est)
            flagged += sum(e.flagged for e in est)
            iterations += [e.icp_iterations for e in est]
            T = np.stack([e.world_from_tool if e.world_from_tool is not None else np.eye(4) for e in est])
            o = np.array([e.opening_m for e in est])
            true_rot = matrix_from_rot6d(truth[:, 3:9])
            raw_pos.append(np.linalg.norm(T[:, :3, 3] - truth[:, :3], axis=1) * 1000)
            raw_rot.append(rotation_angle_deg(T[:, :3, :3], true_rot))
            raw_opn.append(np.abs(o - truth[:, 9]) * 1000)
            if row.as_labels:
                lab = labels_from_estimates(est, cfg)
                pos.append(np.linalg.norm(lab.state[:, :3] - truth[:, :3], axis=1) * 1000)
                rot.append(rotation_angle_deg(matrix_from_rot6d(lab.state[:, 3:9]), true_rot))
                opn.append(np.abs(lab.state[:, 9] - truth[:, 9]) * 1000)
                grip = lab.action[:, 9]
            else:
                pos.append(raw_pos[-1])
                rot.append(raw_rot[-1])
                opn.append(raw_opn[-1])
                grip = gripper_commands(o, cfg.action.gripper_leads())
            bad_unflagged += int(np.sum((pos[-1] > 5.0) & ~np.array([e.flagged for e in est])))
            agree.append(np.sign(grip) == np.sign(commanded))
        corrections = calibration["corrections"]
        moved = [c.moved(v.camera_to_world) for c, v in zip(corrections, calibration["first_views"], strict=False)
                 ] if corrections is not None else []
        anchor_record = calibration.get("anchor_record")
        return {
            "position_error_mm": _stats(np.concatenate(pos)), "rotation_error_deg": _stats(np.concatenate(rot)),
            "opening_error_mm": _stats(np.concatenate(opn)),
            "gripper_command_agreement": round(float(np.concatenate(agree).mean()), 4),
            "flagged_frames": int(flagged), "unflagged_frames_over_5mm": bad_unflagged, "frames": frames,
            # per frame, of the fit taken (0 for the reference, whose ICP is Open3D's): unlike
            # frames/s, a count the machine's load does not move
            "icp_iterations": {"median": float(np.median(iterations)), "mean": round(float(np.mean(iterations)), 2)},
            "tracker_before_smoothing": {"position_error_mm": _stats(np.concatenate(raw_pos)),
                                         "rotation_error_deg": _stats(np.concatenate(raw_rot)),
                                         "opening_error_mm": _stats(np.concatenate(raw_opn))},
            **({"self_calibration_s": round(calibration["calib_s"], 1),
                "self_calibration_moved_mm_deg": [[round(a, 2), round(b, 3)] for a, b in moved]} if row.selfcal else {}),
            **({"world_anchor": anchor_record} if anchor_record is not None else {}),
            "frames_per_s_per_core" if a.cores == 1 else "frames_per_s": round(frames / seconds, 2),
        }

    def run(rows: dict[str, Row]) -> dict[str, dict]:
        calibrations = {name: calibrate(row) for name, row in rows.items()}
        tracked = track(rows, calibrations)
        return {name: summarise(row, *tracked[name], calibrations[name]) for name, row in rows.items()}

    os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[: a.cores]))
    # outside the timed loops: the look-up tables (built once per process) and the compiled kernels
    # (numba compiles on a checkout's first call, seconds that would land in the first timed row)
    GripperTracker(model, cfg.tracker).update(fuse_tool_points(episodes[0][1][0], colour, erode_px=cfg.erode_px,
                                                               points=cfg.points))
    calibration = CalibrationErrorConfig(translation_m=a.calibration_error_mm / 1000, rotation_deg=a.calibration_error_deg)

    def rig_row(name: str) -> Row:
        sensor, *extra = name.split("+")
        unknown = set(extra) - {"calibration", "selfcal", "anchor"}
        if unknown:
            raise SystemExit(f"--rigs {name!r}: unknown suffix {sorted(unknown)} (use +calibration, +selfcal, +anchor)")
        if "anchor" in extra and "selfcal" not in extra:
            raise SystemExit(f"--rigs {name!r}: +anchor is a step of self-calibration: add +selfcal")
        rig = RigModelConfig(sensor=sensor, calibration_error=calibration if "calibration" in extra
                             else CalibrationErrorConfig())
        return Row(lambda: GripperTracker(model, cfg.tracker), rig, selfcal="selfcal" in extra, anchor="anchor" in extra)

    rig_rows = {name: rig_row(name) for name in a.rigs.split(",") if name}  # flags checked before any tracking
    # the reference in a pass of its own: its Open3D KD-trees, interleaved, would evict our
    # look-up tables from the cache between our frames and slow our rows for its sake; its
    # ratio to ours (~30x) is not one the machine's load could turn
    reference = run({"reference": Row(lambda: ReferenceTracker(model), as_labels=False)})["reference"]
    ours_and_rigs = run({"ours": Row(lambda: GripperTracker(model, cfg.tracker)), **rig_rows})
    ours = ours_and_rigs.pop("ours")
    rigs = ours_and_rigs
    ratio = {k: round(ours[k]["median"] / max(reference[k]["median"], 1e-9), 4)
             for k in ("position_error_mm", "rotation_error_deg", "opening_error_mm")}
    fps = "frames_per_s_per_core" if a.cores == 1 else "frames_per_s"
    ratio[fps] = round(ours[fps] / reference[fps], 3)
    print(json.dumps({"benchmark": "labeling", "tasks": a.tasks.split(","), "episodes_per_task": a.episodes,
                      "reconstruction_size_px": a.size_px, "timed_cores": a.cores, "reference": reference, "ours": ours,
                      "ours_on_rig_models": rigs, "calibration_error": {"translation_mm": a.calibration_error_mm,
                                                                        "rotation_deg": a.calibration_error_deg},
                      "ratio_rig_over_clean_fps": {k: round(v[fps] / ours[fps], 3) for k, v in rigs.items()},
                      "ratio_ours_over_reference_medians": ratio}, indent=1))


if __name__ == "__main__":
    main()
