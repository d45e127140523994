"""What a `label` run says of its episodes: the per-episode summary (tracking quality, cameras
that disagree on the tool's depth or on the table, a second object of the tool's colour, an
arm-refined rule's passes) and the messages it prints from it."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from lerobot_precise_labels.labelling.episode import colour_report
from lerobot_precise_labels.labelling.rules import RefinementPass
from lerobot_precise_labels.labelling.surface_agreement import SurfaceAgreementConfig


def depth_disagreement(summary: list[dict], max_offset_m: float) -> dict[str, dict[int, float]]:
    """Cameras whose median depth offset in an episode exceeds ``max_offset_m``: camera -> episode -> mm."""
    out: dict[str, dict[int, float]] = {}
    for row in summary:
        for cam, mm in (row.get("camera_depth_offset_median_mm") or {}).items():
            if mm is not None and abs(mm) > max_offset_m * 1000:
                out.setdefault(cam, {})[row["episode_index"]] = mm
    return out


def depth_disagreement_text(disagreeing: dict[str, dict[int, float]]) -> str:
    """What `label` tells the user of cameras that see the tool nearer or farther than the fits."""
    parts = []
    for cam, episodes in disagreeing.items():
        values = np.array(list(episodes.values()))
        parts.append(f"camera {cam}'s depth disagrees with the other cameras by {np.median(values):+.1f} mm "
                     f"(median over {len(values)} episode(s), e.g. episode {next(iter(episodes))})")
    return ("; ".join(parts) + ". Its frames beyond the bound are flagged; enable self-calibration "
            "(--labeller.self_calibration.enabled=true) or recalibrate that camera (docs/real_rig.md)")


def robot_check_text(record: dict) -> str:
    """What `label --check_robot` tells the user."""
    from lerobot_precise_labels.sim.robot_check import robot_check_summary

    s = robot_check_summary(record)
    text = f"{s['feasible_episodes']} of {s['episodes']} episodes are feasible for the {s['robot']}"
    if s["infeasible"]:
        shown = list(s["infeasible"].items())[:5]
        text += "; infeasible: " + "; ".join(f"episode {e} from frame {v['first_frame']} ({', '.join(v['why'])})"
                                             for e, v in shown)
        if len(s["infeasible"]) > len(shown):
            text += f"; and {len(s['infeasible']) - len(shown)} more"
        text += (" (label.robot_* columns, meta/robot_check/ pictures; `mix --hd_robot_feasible=true` leaves them "
                 "out; docs/robot_check.md)")
    return text


def surface_disagreement(summary: list[dict]) -> dict[str, dict[int, float]]:
    """Cameras that put the table elsewhere than the others in an episode whose frames were
    flagged for it: camera -> episode -> mm."""
    out: dict[str, dict[int, float]] = {}
    for row in summary:
        if row.get("surface_disagreement"):
            for cam in row["surface_disagreement"]:
                out.setdefault(cam, {})[row["episode_index"]] = row["surface_offset_mm"][cam]
    return out


def surface_disagreement_text(disagreeing: dict[str, dict[int, float]], max_offset_m: float) -> str:
    """What `label` tells the user of cameras that see the table where the others do not."""
    parts = []
    for cam, episodes in disagreeing.items():
        values = np.array(list(episodes.values()))
        parts.append(f"camera {cam} puts the table {np.median(values):+.1f} mm off the other cameras' plane "
                     f"(median over {len(values)} episode(s), e.g. episode {next(iter(episodes))})")
    return ("; ".join(parts) + f": beyond {1000 * max_offset_m:.1f} mm its depth scale or extrinsics are off by "
            "enough to move the labels by millimetres, so every frame of those episodes is flagged. Enable "
            "self-calibration (--labeller.self_calibration.enabled=true) or recalibrate that camera "
            "(docs/real_rig.md)")


def episode_summary(per_episode: list[dict], cameras: list[str] | None = None,
                    max_surface_offset_m: float = SurfaceAgreementConfig.max_offset_m) -> list[dict]:
    """Per episode: tracking quality, each camera's median depth offset against the fits
    (labelling/identity.py) with the frames flagged because the cameras disagree, and for a rule
    that refines its actions on the simulated arm (``ilc``) the arm's tracking error after each
    pass (the first: before any update)."""
    summary = []
    for i, p in enumerate(per_episode):
        row = {"episode_index": i, "frames": int(len(p["state"])), "flagged_frames": int(p["flagged"].sum()),
               "reinitialised_frames": int(p["reinitialised"].sum()),
               "median_fitness": float(np.median(p["fitness"])), "median_rmse_mm": float(np.median(p["rmse_m"]) * 1000),
               "min_tool_points": int(p["num_points"].min())}
        offsets = np.asarray(p.get("camera_depth_offset_m", np.zeros((0, 0))), dtype=np.float64)
        if offsets.ndim == 2 and offsets.size:
            names = cameras if cameras and len(cameras) == offsets.shape[1] else [str(c) for c in range(offsets.shape[1])]
            row["camera_depth_offset_median_mm"] = {
                name: (round(float(np.median(col[np.isfinite(col)])) * 1000, 2) if np.isfinite(col).any() else None)
                for name, col in zip(names, offsets.T, strict=True)}
            row["depth_disagreement_frames"] = int(np.asarray(p.get("depth_disagreement", [])).sum())
        surface = np.asarray(p.get("surface_offset_m", np.zeros(0)), dtype=np.float64)
        if surface.size:
            names = cameras if cameras and len(cameras) == surface.size else [str(c) for c in range(surface.size)]
            row["surface_offset_mm"] = {name: (round(float(o) * 1000, 2) if np.isfinite(o) else None)
                                        for name, o in zip(names, surface, strict=True)}
            if np.asarray(p.get("surface_disagreement", [])).any():
                row["surface_disagreement"] = [name for name, o in row["surface_offset_mm"].items()
                                               if o is not None and abs(o) > 1000 * max_surface_offset_m]
        colour = colour_report(p)
        if colour.suspicious:
            row["colour_elsewhere"] = {"frames": colour.frames, "cameras": [cameras[c] if cameras and c < len(cameras)
                                                                            else str(c) for c in colour.cameras],
                                       "largest_voxels": colour.largest_voxels, "static": colour.static,
                                       "text": colour.text(f"episode {i}", cameras)}
        if len(p.get("refinement", ())):
            row["action_refinement_passes"] = [asdict(RefinementPass.from_row(r)) for r in p["refinement"]]
        summary.append(row)
    return summary
