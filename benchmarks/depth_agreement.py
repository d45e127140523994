"""Labels under uncalibrated depth: how many frames to acquire, how many flagged, how many wrong
and unflagged, over draws of per-camera depth-scale bias, sensor noise and extrinsic error.

    uv run python benchmarks/depth_agreement.py --roots=<converted HD dataset>[,<another task's>...]
        [--draws=20] [--sensor=structured_light] [--scale_bias_std=0.005] [--calibration_error_m=0.0015]
        [--self_calibration=false,true] [--max_frames=0] [--episodes=2] [--first_draw=0]

Each draw d is a rig (sim/rig_model.py with seed d: each camera's depth-scale bias drawn
with ``--scale_bias_std``, ``--calibration_error_m`` of extrinsic error per camera and a tenth of
a degree per millimetre, the sensor's noise) looking at episode d mod E of a root. Every frame
is tracked as `label` tracks it, and the frame's fit is checked by the identity test and the
per-camera depth agreement (labelling/identity.py), and the episode by the cameras' agreement on
the table's plane (labelling/surface_agreement.py). With ``--self_calibration=true`` the
draw's cameras are first corrected from the same episode's frames (`label`'s self-calibration
sample, labelling/self_calibration.py), as `label --labeller.self_calibration.enabled=true`
does once per dataset.

Printed as JSON per (root, self-calibration): per draw the drawn biases, the frames until the
first trusted fit, the flagged fraction (and the part the depth agreement flags), and the
frames more than 5 mm off the simulator's truth that no flag catches: with the tracker's and
the identity test's flags alone ("before"), with the depth agreement ("with_agreement") and with
the table-plane check too ("with_surface"); an episode the table check flags whole although its
other frames were all right is a "surface_false_alarm" (labels lost, none wrong).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flags import parse


@dataclass
class DepthAgreementBenchConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    roots: str = "runs/quickstart/lift_hd"  # converted HD datasets with depth and audit.true_state, comma-separated
    draws: int = 20
    first_draw: int = 0  # draws first_draw .. draws-1 (the rest of an interrupted run: each draw prints its own line)
    sensor: str = "structured_light"
    scale_bias_std: float = 0.005
    calibration_error_m: float = 0.0015
    self_calibration: str = "false,true"
    max_frames: int = 0  # frames per episode (0: all)
    episodes: int = 2  # episodes read per root (draw d looks at episode d mod this)
    max_error_mm: float = 5.0


def _median(x) -> float | None:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return round(float(np.median(x)), 3) if len(x) else None


def main() -> None:
    a = parse(DepthAgreementBenchConfig)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.contract import AUDIT_TRUE_STATE
    from lerobot_precise_labels.labelling.episode import LabellerConfig, dataset_camera_frames
    from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
    from lerobot_precise_labels.labelling.identity import model_explained
    from lerobot_precise_labels.labelling.observe import fuse_tool_points
    from lerobot_precise_labels.labelling.rig_correction import self_calibration_sample
    from lerobot_precise_labels.labelling.self_calibration import (
        SelfCalibrationConfig,
        apply_corrections,
        self_calibrate,
    )
    from lerobot_precise_labels.labelling.surface_agreement import episode_agreement, surface_agreement
    from lerobot_precise_labels.labelling.tracker import GripperTracker
    from lerobot_precise_labels.sim.rig_model import CalibrationErrorConfig, RigDegrader, RigModelConfig

    cfg = LabellerConfig()
    model = panda_gripper_model(cfg.model_spacing_m)
    depth_range = (cfg.points.depth_min_m, cfg.points.depth_max_m)
    modes = [m.strip().lower() == "true" for m in a.self_calibration.split(",") if m.strip()]
    out = []
    for root in [Path(r) for r in a.roots.split(",") if r]:
        ds = LeRobotDataset(f"local/{root.name}", root=root, depth_output_unit="m")
        colour = LabellerConfig(tool_rgba=None).colour_range()
        truth_all = np.asarray(ds.hf_dataset.with_format("numpy")[AUDIT_TRUE_STATE], dtype=np.float64)
        episodes = []
        for e in range(min(a.episodes, ds.meta.total_episodes)):
            lo, hi = int(ds.meta.episodes[e]["dataset_from_index"]), int(ds.meta.episodes[e]["dataset_to_index"])
            n = hi - lo if a.max_frames <= 0 else min(a.max_frames, hi - lo)
            episodes.append((list(dataset_camera_frames(ds, e, range(n))), truth_all[lo:lo + n]))
        for selfcal in modes:
            rows = []
            for d in range(a.first_draw, a.draws):
                views_all, truth = episodes[d % len(episodes)]
                rig = RigModelConfig(sensor=a.sensor, scale_bias_std=a.scale_bias_std, seed=d,
                                     calibration_error=CalibrationErrorConfig(
                                         translation_m=a.calibration_error_m, rotation_deg=100.0 * a.calibration_error_m))
                degrade = RigDegrader(rig, stream=d)
                frames = [degrade(v) for v in views_all]
                biases = [round(100 * degrade.camera_errors(i, v.K, v.camera_to_world)[0], 3)
                          for i, v in enumerate(views_all[0])]
                t0 = time.perf_counter()
                corrections = None
                if selfcal:
                    sc = SelfCalibrationConfig(enabled=True)
                    sample = self_calibration_sample([len(frames)], sc.max_frames)
                    cal_frames = []
                    for _, run in sample:
                        cal_frames += [frames[i] for i in run] + [None]
                    corrections = self_calibrate(cal_frames, model, colour, tracker=cfg.tracker, points=cfg.points,
                                                 cfg=sc).corrections
                calib_s = time.perf_counter() - t0
                tracker = GripperTracker(model, cfg.tracker)
                err, base_flag, agree_flag, offsets, surface_checks = [], [], [], [], []
                for index, views in enumerate(frames):
                    views = apply_corrections(views, corrections)
                    if cfg.surface_agreement.checked(index):
                        surface_checks.append(surface_agreement(views, colour, cfg.surface_agreement, depth_range,
                                                                seed=index))
                    est = tracker.update(fuse_tool_points(views, colour, points=cfg.points))
                    if est.world_from_tool is None:
                        err.append(np.nan), base_flag.append(True), agree_flag.append(False)
                        offsets.append([np.nan] * len(views))
                        continue
                    v = model_explained(views, colour, est.world_from_tool, est.opening_m, tracker.model,
                                        cfg.identity, depth_range)
                    err.append(1000 * float(np.linalg.norm(est.world_from_tool[:3, 3] - truth[len(err), :3])))
                    flagged = est.flagged or not v.passes(cfg.identity)
                    base_flag.append(flagged)
                    agree_flag.append(not flagged and cfg.depth_agreement.disagrees(v))
                    offsets.append(list(v.camera_offset_m) if not est.flagged else [np.nan] * len(views))
                err, bf, af = np.array(err), np.array(base_flag), np.array(agree_flag)
                off = np.nan_to_num(err, nan=np.inf) > a.max_error_mm
                surface = episode_agreement(surface_checks)
                surface_fails = bool(surface is not None and surface.disagreeing(cfg.surface_agreement))
                flagged = bf | af
                with_surface = flagged | surface_fails
                trusted = np.flatnonzero(~flagged)
                offs = np.array(offsets, dtype=np.float64)
                rows.append({
                    "draw": d, "episode": d % len(episodes), "frames": len(err), "depth_scale_bias_percent": biases,
                    "frames_to_acquire": int(trusted[0]) if len(trusted) else None,
                    "flagged_fraction": round(float(flagged.mean()), 4),
                    "flagged_by_agreement": int(af.sum()),
                    "over_5mm_unflagged_before": int((off & ~bf).sum()),
                    "over_5mm_unflagged_with_agreement": int((off & ~flagged).sum()),
                    "surface_offset_mm": None if surface is None else surface.to_record()["offsets_mm"],
                    "surface_flags_episode": surface_fails,
                    "over_5mm_unflagged_with_surface": int((off & ~with_surface).sum()),
                    # the episode had unflagged labels, all right, before the surface test: its flags
                    # are a false alarm (labels lost, none wrong)
                    "surface_false_alarm": surface_fails and bool((~flagged).any()) and not bool((off & ~flagged).any()),
                    "max_unflagged_error_mm": round(float(np.nanmax(np.where(flagged, np.nan, err))), 2)
                    if len(trusted) else None,
                    "position_error_median_mm": _median(err[~flagged]),
                    "camera_offset_median_mm": [_median(1000 * offs[:, c]) for c in range(offs.shape[1])],
                    "self_calibration_s": round(calib_s, 1) if selfcal else None,
                })
                print(json.dumps(rows[-1]), flush=True)
            acquired = [r["frames_to_acquire"] for r in rows]
            out.append({
                "root": str(root), "self_calibration": selfcal, "draws": len(rows),
                "never_acquired": sum(x is None for x in acquired),
                "frames_to_acquire_median": _median([x for x in acquired if x is not None]),
                "flagged_fraction_median": _median([r["flagged_fraction"] for r in rows]),
                "flagged_fraction_max": max(r["flagged_fraction"] for r in rows),
                "episodes_over_2pct_flagged": sum(r["flagged_fraction"] > 0.02 for r in rows),
                "over_5mm_unflagged_before": sum(r["over_5mm_unflagged_before"] for r in rows),
                "over_5mm_unflagged_with_agreement": sum(r["over_5mm_unflagged_with_agreement"] for r in rows),
                "over_5mm_unflagged_with_surface": sum(r["over_5mm_unflagged_with_surface"] for r in rows),
                "episodes_flagged_by_surface": sum(r["surface_flags_episode"] for r in rows),
                "surface_false_alarms": sum(r["surface_false_alarm"] for r in rows),
                "frames": sum(r["frames"] for r in rows), "per_draw": rows,
            })
    print(json.dumps({"benchmark": "depth_agreement", "sensor": a.sensor, "scale_bias_std": a.scale_bias_std,
                      "max_surface_offset_m": cfg.surface_agreement.max_offset_m,
                      "calibration_error_m": a.calibration_error_m,
                      "max_camera_offset_m": cfg.depth_agreement.max_camera_offset_m, "results": out}, indent=1))


if __name__ == "__main__":
    main()
