"""`lerobot-precise-labels eval-labels`: how good the labels are, with or without ground truth.

With the ground truth kept in ``audit.*`` (simulated data): position (mm), rotation (deg) and
opening (mm) errors as median / p95 / max over the frames that were not flagged, the
gripper-command agreement with the commanded gripper, and the counts of flagged and
re-initialised frames (flagged frames are also scored, so a loss never hides). Figures: error
over time per episode, and the estimated gripper model (green) and the true one (red) drawn
over a reconstruction camera's image.

Without ground truth (a real recording): what the labeller knows about each frame: the fit's
fitness and RMS distance, the tool points seen, flagged and re-initialised frames, and how far
the temporal smoother moved the tracker's estimate (``label.raw_state`` -> state: a per-frame
noise reading in mm and deg). Unflagged frames the smoother moved far more than the episode's
typical frame are listed as *suspect* (a short wrong excursion of the track looks like that).
Figures: those quantities over time, and the estimated model over the camera images, which is
the check a person makes by eye.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_precise_labels.contract import (
    ACCURACY_FILE,
    AUDIT_COMMANDED_ACTION,
    AUDIT_TRUE_STATE,
    RAW_STATE,
    read_calibration,
    read_sidecar,
    rgb_key,
)
from lerobot_precise_labels.geometry import matrix_from_rot6d, rotation_angle_deg


@dataclass
class EvalLabelsConfig:
    root: Path = Path("data/lift_iiwa_labelled")
    json: bool = False  # print only the JSON
    figures_dir: Path | None = None  # default: <root>/../<name>_eval
    overlay_frames: int = 4  # frames drawn with the estimated model over the image
    save: bool = True  # write the report into <root>/meta/label_accuracy.json (read by the dataset card)


def _stats(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": round(float(np.median(x)), 4), "p95": round(float(np.percentile(x, 95)), 4),
            "max": round(float(np.max(x)), 4)}


def _columns(dataset) -> dict[str, np.ndarray]:
    table = dataset.hf_dataset.with_format("numpy")
    keys = ["observation.state", "action", "episode_index", "frame_index"]
    keys += [k for k in (AUDIT_TRUE_STATE, AUDIT_COMMANDED_ACTION, RAW_STATE, "label.fitness", "label.rmse_m",
                         "label.num_points") if k in dataset.meta.features]
    cols = {k: np.asarray(table[k]) for k in keys}
    for k in ("label.flagged", "label.reinitialised"):
        cols[k] = np.asarray(table[k]).reshape(-1) if k in dataset.meta.features else np.zeros(len(cols["action"]))
    return cols


def evaluate(root: Path) -> tuple[dict, dict]:
    if not (Path(root) / "meta" / "info.json").exists():  # before LeRobot is imported: a refusal in seconds
        raise FileNotFoundError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(f"local/{Path(root).name}", root=root)
    if AUDIT_TRUE_STATE not in dataset.meta.features:
        return evaluate_without_truth(dataset, root)
    c = _columns(dataset)
    est, true = c["observation.state"], c[AUDIT_TRUE_STATE]
    pos_mm = np.linalg.norm(est[:, :3] - true[:, :3], axis=1) * 1000
    rot_deg = rotation_angle_deg(matrix_from_rot6d(est[:, 3:9]), matrix_from_rot6d(true[:, 3:9]))
    open_mm = np.abs(est[:, 9] - true[:, 9]) * 1000
    flagged = c["label.flagged"].astype(bool)
    ok = ~flagged
    agree = np.sign(c["action"][:, 9]) == np.sign(c[AUDIT_COMMANDED_ACTION][:, 9])
    # how far the action labels land from the setpoints the demonstrator's controller was really
    # given (an arm with the same OSC law): what the action rule is for (docs/actions.md)
    act, cmd = c["action"], c[AUDIT_COMMANDED_ACTION]
    setpoint_mm = np.linalg.norm(act[:, :3] - cmd[:, :3], axis=1) * 1000
    setpoint_deg = rotation_angle_deg(matrix_from_rot6d(act[:, 3:9]), matrix_from_rot6d(cmd[:, 3:9]))
    report = {
        "root": str(root), "episodes": int(dataset.meta.total_episodes), "frames": int(len(est)),
        "position_error_mm": _stats(pos_mm[ok]), "rotation_error_deg": _stats(rot_deg[ok]),
        "opening_error_mm": _stats(open_mm[ok]),
        "gripper_command_agreement": round(float(agree.mean()), 4),
        "flagged_frames": int(flagged.sum()), "reinitialised_frames": int(c["label.reinitialised"].sum()),
        "flagged_frames_position_error_mm": _stats(pos_mm[flagged]),
        "unflagged_frames_over_10mm": int((pos_mm[ok] > 10).sum()),
        "action_vs_commanded_position_mm": _stats(setpoint_mm),
        "action_vs_commanded_rotation_deg": _stats(setpoint_deg),
    }
    series = {"episode": c["episode_index"].reshape(-1), "frame": c["frame_index"].reshape(-1), "pos_mm": pos_mm,
              "rot_deg": rot_deg, "open_mm": open_mm, "flagged": flagged, "dataset": dataset}
    return report, series


# an unflagged frame that the smoother moved by more than this many times the episode's median
# move (and by more than SUSPECT_MIN_MM) is listed as suspect. Measured on lift/stack/square
# (150 frames each): true trajectories 4.9-6.0x at the fastest motion (max 0.27 mm);
# structured_light + calibration error + self-calibration 2.6-2.9x (max 1.4 mm)
SUSPECT_RATIO = 10.0
SUSPECT_MIN_MM = 2.0


def evaluate_without_truth(dataset, root: Path) -> tuple[dict, dict]:
    """The quality report of a labelled dataset that has no ground truth (module docstring)."""
    if "label.flagged" not in dataset.meta.features:
        raise ValueError(f"{root}: neither ground truth ({AUDIT_TRUE_STATE}) nor the labeller's quality columns "
                         f"(label.*): label it with `lerobot-precise-labels label` first")
    c = _columns(dataset)
    state = c["observation.state"]
    raw = c.get(RAW_STATE, state)
    flagged = c["label.flagged"].astype(bool)
    episode = c["episode_index"].reshape(-1)
    moved_mm = np.linalg.norm(state[:, :3] - raw[:, :3], axis=1) * 1000
    moved_deg = rotation_angle_deg(matrix_from_rot6d(state[:, 3:9]), matrix_from_rot6d(raw[:, 3:9]))
    suspect = np.zeros(len(state), dtype=bool)
    for e in np.unique(episode):
        sel = episode == e
        typical = max(float(np.median(moved_mm[sel])), 1e-6)
        suspect[sel] = (moved_mm[sel] > SUSPECT_RATIO * typical) & (moved_mm[sel] > SUSPECT_MIN_MM) & ~flagged[sel]
    fitness = c["label.fitness"].reshape(-1)
    rmse_mm = c["label.rmse_m"].reshape(-1) * 1000
    ok = ~flagged
    report = {
        "root": str(root), "ground_truth": False, "episodes": int(dataset.meta.total_episodes),
        "frames": int(len(state)),
        "fitness": _stats(fitness[ok]), "fit_rmse_mm": _stats(rmse_mm[ok]),
        "tool_points": {"min": int(c["label.num_points"].min()), "median": int(np.median(c["label.num_points"]))},
        "flagged_frames": int(flagged.sum()), "reinitialised_frames": int(c["label.reinitialised"].sum()),
        "smoother_moved_position_mm": _stats(moved_mm[ok]), "smoother_moved_rotation_deg": _stats(moved_deg[ok]),
        "suspect_frames": [{"episode_index": int(episode[i]), "frame_index": int(c["frame_index"].reshape(-1)[i]),
                            "smoother_moved_mm": round(float(moved_mm[i]), 2)} for i in np.flatnonzero(suspect)],
        "gripper_closed_fraction": round(float((c["action"][:, 9] > 0).mean()), 4),
    }
    series = {"episode": episode, "frame": c["frame_index"].reshape(-1), "truth": False, "dataset": dataset,
              "curves": {"fit RMS distance (mm)": rmse_mm, "fitness": fitness,
                         "smoother moved (mm)": moved_mm, "smoother moved (deg)": moved_deg},
              "flagged": flagged}
    return report, series


def plot_errors(series: dict, png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = series.get("curves") or {"position error (mm)": series["pos_mm"], "rotation error (deg)": series["rot_deg"],
                                      "opening error (mm)": series["open_mm"]}
    fig, axes = plt.subplots(len(curves), 1, figsize=(9, 2.3 * len(curves)), sharex=True)
    for ep in np.unique(series["episode"]):
        sel = series["episode"] == ep
        for ax, (label, values) in zip(axes, curves.items(), strict=False):
            ax.plot(series["frame"][sel], values[sel], lw=1, label=f"episode {ep}")
            ax.set_ylabel(label, fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=4)
    axes[-1].set_xlabel("frame")
    fig.suptitle("label error vs ground truth" if series.get("truth", True) else
                 "label quality (no ground truth): fit and smoother per frame")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def plot_overlays(series: dict, png: Path, count: int = 4) -> Path:
    """The estimated gripper model (green) and the true one (red dots) over camera images."""
    from PIL import Image, ImageDraw

    from lerobot_precise_labels.camera_geometry import project_points
    from lerobot_precise_labels.labelling.gripper_model import panda_gripper_model

    dataset = series["dataset"]
    from lerobot_precise_labels.labelling.rig_calibration import dataset_cameras

    cam_rgb, _ = next(iter(dataset_cameras(dataset.meta.features).values()))
    cam = cam_rgb.split(".", 2)[2]
    K, T = read_calibration(dataset.meta.features, cam)
    model = panda_gripper_model(0.004)
    idx = np.linspace(0, len(series["frame"]) - 1, count).astype(int)
    tiles = []
    for i in idx:
        item = dataset[int(i)]
        img = Image.fromarray((item[rgb_key(cam)].permute(1, 2, 0).numpy() * 255).astype(np.uint8)).convert("RGB")
        draw = ImageDraw.Draw(img)
        drawn = [("observation.state", (0, 255, 0))] + ([(AUDIT_TRUE_STATE, (255, 0, 0))] if series.get("truth", True) else [])
        for key, colour in drawn:
            s = item[key].numpy()
            pts, _ = model.points(float(s[9]))
            world = pts @ matrix_from_rot6d(s[3:9]).T + s[:3]
            uv, z = project_points(world, K, T)
            for u, v in uv[z > 0][::3]:
                draw.point((float(u), float(v)), fill=colour)
        draw.text((3, 3), f"ep {series['episode'][i]} f {series['frame'][i]}", fill=(255, 255, 255))
        tiles.append(np.asarray(img))
    png.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(tiles, axis=1)).save(png)
    return png


def eval_labels(cfg: EvalLabelsConfig) -> dict:
    root = Path(cfg.root)
    report, series = evaluate(root)
    robot = read_sidecar(root).extra.get("robot_check")
    if robot:  # a check-robot output: which episodes the robot can follow (sim/robot_check.py)
        report["robot_check"] = {"robot": robot["robot"], "episodes": robot["episodes"],
                                 "feasible_episodes": robot["feasible_episodes"],
                                 "infeasible": {e: {"first_frame": v["first_infeasible_frame"], "why": v["why"]}
                                                for e, v in robot["verdicts"].items() if not v["feasible"]}}
    figures = Path(cfg.figures_dir) if cfg.figures_dir else root.parent / f"{root.name}_eval"
    report["figures"] = {
        ("errors_over_time" if series.get("truth", True) else "quality_over_time"):
            str(plot_errors(series, figures / ("label_errors.png" if series.get("truth", True) else "label_quality.png"))),
        "overlays": str(plot_overlays(series, figures / "label_overlays.png", cfg.overlay_frames)),
    }
    if cfg.save:
        out = root / ACCURACY_FILE
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(report, indent=1))
        os.replace(tmp, out)
    return report


def format_report(report: dict) -> str:
    lines = [f"labels of {report['root']}: {report['episodes']} episodes, {report['frames']} frames"]
    if robot := report.get("robot_check"):
        lines.append(f"  {robot['robot']} can follow {robot['feasible_episodes']} of {robot['episodes']} episodes"
                     + "".join(f"; episode {e} not from frame {v['first_frame']} ({'; '.join(v['why'])})"
                               for e, v in robot["infeasible"].items()))
    if report.get("ground_truth") is False:
        f, r, m = report["fitness"], report["fit_rmse_mm"], report["smoother_moved_position_mm"]
        lines += [f"  no ground truth: fit fitness median {f['median']}, RMS distance median {r['median']} mm "
                  f"(p95 {r['p95']})",
                  f"  the smoother moved the tracker's pose by median {m['median']} mm, p95 {m['p95']}, max {m['max']}",
                  f"  flagged frames {report['flagged_frames']}, re-initialised {report['reinitialised_frames']}, "
                  f"suspect frames {len(report['suspect_frames'])}", json.dumps(report)]
        return "\n".join(lines)
    for key, unit in (("position_error_mm", "mm"), ("rotation_error_deg", "deg"), ("opening_error_mm", "mm")):
        s = report[key]
        lines.append(f"  {key.split('_error')[0]:9s} median {s['median']} {unit}, p95 {s['p95']}, max {s['max']}")
    lines.append(f"  gripper command agreement {report['gripper_command_agreement']:.1%}")
    sp, sr = report["action_vs_commanded_position_mm"], report["action_vs_commanded_rotation_deg"]
    lines.append(f"  action vs the demonstrator's commanded setpoints: position median {sp['median']} mm, "
                 f"p95 {sp['p95']}; rotation median {sr['median']} deg")
    lines.append(f"  flagged frames {report['flagged_frames']}, re-initialised {report['reinitialised_frames']}, "
                 f"unflagged frames over 10 mm {report['unflagged_frames_over_10mm']}")
    lines.append(json.dumps(report))
    return "\n".join(lines)
