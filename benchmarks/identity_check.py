"""Does the identity check tell the gripper from another object of its colour, under depth noise?

    uv run python benchmarks/identity_check.py --root=<converted HD dataset> [--episodes=2]
        [--sensors=none,structured_light,stereo,tof] [--wrong_rgba=1,0,0,1] [--calibration_error_m=0.0015]

Per sensor model (sim/rig_model.py, with ``--calibration_error_m`` of extrinsic error per
camera and a tenth of a degree per millimetre), every frame of the first ``--episodes`` episodes
is tracked twice: with the dataset's own tool colour (right fits) and with ``--wrong_rgba``
(another object's colour: the lift cube's red by default). Printed as JSON per (sensor, colour):
the explained fraction (labelling/identity.py) of the fits, min / median / max, the position
error against the simulator's truth, how many fits the check flags, and how many frames end
more than 5 mm off without a flag, with the tracker's own flags alone and with the check.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flags import parse


@dataclass
class IdentityCheckBenchConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    root: Path = Path("runs/quickstart/lift_hd")  # a converted HD dataset with depth and audit.true_state
    episodes: int = 2
    sensors: str = "none,structured_light,stereo,tof"
    wrong_rgba: str = "1,0,0,1"
    calibration_error_m: float = 0.0015


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if not len(x):
        return {"min": None, "median": None, "max": None}
    return {"min": round(float(x.min()), 4), "median": round(float(np.median(x)), 4), "max": round(float(x.max()), 4)}


def main() -> None:
    a = parse(IdentityCheckBenchConfig)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.contract import AUDIT_TRUE_STATE
    from lerobot_precise_labels.labelling.episode import LabellerConfig, dataset_camera_frames
    from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model
    from lerobot_precise_labels.labelling.identity import model_explained
    from lerobot_precise_labels.labelling.observe import fuse_tool_points
    from lerobot_precise_labels.labelling.tracker import GripperTracker
    from lerobot_precise_labels.sim.rig_model import CalibrationErrorConfig, RigDegrader, RigModelConfig

    ds = LeRobotDataset("local/identity", root=a.root, depth_output_unit="m")
    wrong = tuple(float(c) for c in a.wrong_rgba.split(","))
    results = []
    for sensor in [s for s in a.sensors.split(",") if s]:
        for name, rgba in (("right", None), ("wrong", wrong)):
            cfg = LabellerConfig(tool_rgba=rgba)
            colour, check = cfg.colour_range(), cfg.identity
            fractions, errors, tracker_flags, check_flags, times = [], [], [], [], []
            for ep in range(min(a.episodes, ds.meta.total_episodes)):
                rig = RigModelConfig(sensor=sensor, calibration_error=CalibrationErrorConfig(
                    translation_m=a.calibration_error_m, rotation_deg=100.0 * a.calibration_error_m))
                degrade = RigDegrader(rig, stream=ep)
                tracker = GripperTracker(panda_gripper_model(cfg.model_spacing_m), cfg.tracker)
                e0 = ds.meta.episodes[ep]
                truth = np.stack([ds.hf_dataset[i][AUDIT_TRUE_STATE].numpy()
                                  for i in range(e0["dataset_from_index"], e0["dataset_to_index"])])
                for t, views in enumerate(dataset_camera_frames(ds, ep)):
                    views = degrade(views)
                    est = tracker.update(fuse_tool_points(views, colour, points=cfg.points))
                    if est.world_from_tool is None:
                        fractions.append(np.nan), errors.append(np.nan), tracker_flags.append(True)
                        check_flags.append(True)
                        continue
                    t0 = time.perf_counter()
                    v = model_explained(views, colour, est.world_from_tool,
                                        est.opening_m, tracker.model, check, (cfg.points.depth_min_m, cfg.points.depth_max_m))
                    times.append(time.perf_counter() - t0)
                    fractions.append(v.explained_fraction)
                    errors.append(1000 * float(np.linalg.norm(est.world_from_tool[:3, 3] - truth[t, :3])))
                    tracker_flags.append(est.flagged)
                    check_flags.append(est.flagged or not v.passes(check))
            err, tf, cf = np.array(errors), np.array(tracker_flags), np.array(check_flags)
            off = np.nan_to_num(err, nan=np.inf) > 5.0
            results.append({"sensor": sensor, "colour": name, "rgba": list(cfg.resolved_tool_rgba), "frames": len(err),
                            "explained_fraction": _stats(np.array(fractions)), "position_error_mm": _stats(err),
                            "flagged_by_tracker": int(tf.sum()), "flagged_with_check": int(cf.sum()),
                            "over_5mm_unflagged_tracker_only": int((off & ~tf).sum()),
                            "over_5mm_unflagged_with_check": int((off & ~cf).sum()),
                            "right_fits_flagged_by_check": int((~off & cf & ~tf).sum()),
                            "check_ms_per_frame_median": round(1000 * float(np.median(times)), 2) if times else None})
    print(json.dumps({"benchmark": "identity_check", "root": str(a.root), "min_explained": LabellerConfig().identity.min_explained,
                      "results": results}, indent=1))


if __name__ == "__main__":
    main()
