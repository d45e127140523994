"""`lerobot-precise-labels fit-action-model`: calibrate the ``fitted`` action rule on TD data.

A TD dataset holds, per frame, the robot's realised tool pose (``observation.state``, from
proprioception) and the setpoint it was commanded (``action``). The fit finds the linear
window model ``setpoint - pose = f(poses around t)`` (:func:`~.actions.fit_window_model`) and
the gripper's leads, closing and opening (the look-aheads at which the finger motion best
predicts the commands). A
few episodes are held out; the model saved is the one fitted without them, so the held-out
errors in its file describe exactly what it does on TD episodes it has not seen.

    lerobot-precise-labels fit-action-model --td_root=data/lift_td --output=runs/lift_action_model.json
    lerobot-precise-labels label ... --labeller.action.type=fitted --labeller.action.model=runs/lift_action_model.json
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_precise_labels.geometry import matrix_from_rot6d, rotation_angle_deg
from lerobot_precise_labels.labelling.rules import (
    ControllerInverseConfig,
    GripperLeads,
    NextPoseConfig,
    WindowModel,
    apply_window_filter,
    fit_window_model,
)


@dataclass
class FitActionModelConfig:
    """Fit the ``fitted`` action rule on a TD dataset's (realised pose, commanded setpoint) pairs."""

    td_root: Path = Path("data/lift_td")
    output: Path = Path("runs/action_model.json")
    repo_id: str | None = None  # only names the dataset; it is read from td_root
    # frame offsets of the window, relative to t (0 excluded): from window_first to window_last
    window_first_frame: int = -3
    window_last_frame: int = 8
    # the pose noise the model should tolerate (see fit_window_model): about the labeller's
    # error on a realistic rig; 0 fits true poses exactly and amplifies 1 mm of noise ~5x
    position_noise_m: float = 0.0005
    rotation_noise_deg: float = 0.1
    held_out_fraction: float = 0.2  # of the episodes, at least one when there are two or more
    max_gripper_lead_frames: int = 6  # closing leads tried: 0 .. this
    max_gripper_release_lead_frames: int = 10  # opening leads tried: 0 .. this
    seed: int = 0

    def __post_init__(self):
        self.td_root, self.output = Path(self.td_root), Path(self.output)
        if not self.window_first_frame < 0 < self.window_last_frame:
            raise ValueError(f"the window must straddle t: window_first_frame < 0 < window_last_frame, got "
                             f"{self.window_first_frame}..{self.window_last_frame}")
        if not 0.0 <= self.held_out_fraction < 1.0:
            raise ValueError(f"--held_out_fraction must be in [0, 1), got {self.held_out_fraction}")
        if self.position_noise_m < 0 or self.rotation_noise_deg < 0:
            raise ValueError("noise levels must be >= 0")
        if self.max_gripper_lead_frames < 0 or self.max_gripper_release_lead_frames < 0:
            raise ValueError("--max_gripper_lead_frames and --max_gripper_release_lead_frames must be >= 0")
        if self.output.suffix != ".json":
            raise ValueError(f"--output must end in .json, got {self.output}")


@dataclass
class TdEpisode:
    index: int
    pos_m: np.ndarray  # (T, 3) realised
    rot: np.ndarray  # (T, 3, 3) realised
    opening_m: np.ndarray  # (T,)
    goal_pos_m: np.ndarray  # (T, 3) commanded
    goal_rot: np.ndarray  # (T, 3, 3) commanded
    gripper: np.ndarray  # (T,) commanded, -1 open .. +1 close


def read_td_episodes(root: Path, repo_id: str | None = None) -> list[TdEpisode]:
    """Realised poses and commanded setpoints of every episode; refuses data whose actions are
    not commands (HD, relabelled or estimated), naming the dataset and what is wrong."""
    from lerobot_precise_labels.contract import (
        ACTION_KEY,
        ROLE_CODES,
        STATE_KEY,
        STATE_SOURCE_CODES,
        check_environment_state,
    )

    root = Path(root)
    if not (root / "meta" / "info.json").exists():  # before LeRobot is imported: a refusal in seconds
        raise ValueError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = json.loads((root / "meta" / "info.json").read_text())["features"]
    for key in (STATE_KEY, ACTION_KEY):
        if key not in features:
            raise ValueError(f"{root}: no {key!r} feature; a TD dataset needs realised poses and commanded actions")
        if tuple(features[key]["shape"]) != (10,):
            raise ValueError(f"{root}: {key!r} has shape {features[key]['shape']}, expected (10,) "
                             "(position, 6D rotation, opening / gripper)")
    check_environment_state(features, root)
    table = LeRobotDataset(repo_id or f"local/{root.name}", root=root).hf_dataset.with_format("numpy")
    columns = set(table.column_names)
    if "audit.role" in columns:
        roles = np.unique(np.asarray(table["audit.role"]).reshape(-1))
        if np.any(roles != ROLE_CODES["td"]):
            raise ValueError(f"{root}: holds human demonstrations (audit.role); their actions are labels, not the "
                             "commanded setpoints a fit needs: give a TD (robot) dataset")
    if "audit.state_source" in columns:
        sources = np.unique(np.asarray(table["audit.state_source"]).reshape(-1))
        if np.any(sources != STATE_SOURCE_CODES["proprioception"]):
            raise ValueError(f"{root}: its states were relabelled (audit.state_source != proprioception); fit on the "
                             "TD dataset as recorded")
    if "audit.commanded_action" in columns:
        commanded = np.asarray(table["audit.commanded_action"])
        if not np.allclose(commanded, np.asarray(table[ACTION_KEY]), atol=1e-5):
            raise ValueError(f"{root}: its actions differ from audit.commanded_action (relabelled); fit on the TD "
                             "dataset as recorded")
    state, action = np.asarray(table[STATE_KEY], np.float64), np.asarray(table[ACTION_KEY], np.float64)
    if not (np.isfinite(state).all() and np.isfinite(action).all()):
        raise ValueError(f"{root}: non-finite values in {STATE_KEY!r} or {ACTION_KEY!r}")
    episode = np.asarray(table["episode_index"]).reshape(-1)
    out = []
    for e in np.unique(episode):
        rows = episode == e
        s, a = state[rows], action[rows]
        out.append(TdEpisode(int(e), s[:, :3], matrix_from_rot6d(s[:, 3:9]), s[:, 9], a[:, :3],
                             matrix_from_rot6d(a[:, 3:9]), a[:, 9]))
    return out


def setpoint_errors(episodes: list[TdEpisode], filt) -> dict:
    """Median / p95 position (mm) and rotation (deg) error of a filter's setpoints."""
    pos, rot = [], []
    for ep in episodes:
        gp, gr = apply_window_filter(ep.pos_m, ep.rot, filt)
        pos.append(np.linalg.norm(gp - ep.goal_pos_m, axis=1) * 1000)
        rot.append(rotation_angle_deg(gr, ep.goal_rot))
    p, r = np.concatenate(pos), np.concatenate(rot)
    return {"position_mm": {"median": round(float(np.median(p)), 3), "p95": round(float(np.percentile(p, 95)), 3)},
            "rotation_deg": {"median": round(float(np.median(r)), 4), "p95": round(float(np.percentile(r, 95)), 4)},
            "frames": int(len(p))}


def gripper_agreement(episodes: list[TdEpisode], leads: GripperLeads, open_margin_m: float = 0.004,
                      motion_m: float = 0.001) -> float:
    from lerobot_precise_labels.labelling.episode import gripper_commands

    hits = [np.sign(gripper_commands(ep.opening_m, leads, open_margin_m, motion_m)) == np.sign(ep.gripper)
            for ep in episodes]
    return float(np.mean(np.concatenate(hits)))


def fit_model(train: list[TdEpisode], test: list[TdEpisode], cfg: FitActionModelConfig,
              provenance: dict | None = None) -> WindowModel:
    """The window model and gripper leads fitted on ``train``, with its errors on ``test``."""
    offsets = [o for o in range(cfg.window_first_frame, cfg.window_last_frame + 1) if o != 0]
    filt = fit_window_model([(ep.pos_m, ep.rot, ep.goal_pos_m, ep.goal_rot) for ep in train], offsets,
                            cfg.position_noise_m, np.deg2rad(cfg.rotation_noise_deg))
    grid = {(c, r): gripper_agreement(train, GripperLeads(c, r)) for c in range(cfg.max_gripper_lead_frames + 1)
            for r in range(cfg.max_gripper_release_lead_frames + 1)}
    # ties go to the leads nearest the defaults: TD data without a release (lift) says nothing of
    # the release lead, and must not make it 0
    d = GripperLeads()
    best = max(grid, key=lambda k: (grid[k], -abs(k[0] - d.close_frames) - abs(k[1] - d.release_frames)))
    lead = GripperLeads(*best)
    held_out: dict = {}
    if test:
        held_out = {"episodes": [ep.index for ep in test], "fitted": setpoint_errors(test, filt),
                    "gripper_agreement": round(gripper_agreement(test, lead), 4),
                    # the other rules on the same held-out episodes, for comparison
                    "next_pose_1": setpoint_errors(test, NextPoseConfig(frames=1).window_filter()),
                    "controller_inverse": setpoint_errors(test, ControllerInverseConfig().window_filter())}
    return WindowModel(
        offsets=[int(o) for o in filt.offsets], position_weights=filt.position_weights.round(6).tolist(),
        rotation_weights=filt.rotation_weights.round(6).tolist(), position_bias_m=filt.position_bias_m.round(7).tolist(),
        gripper_lead_frames=lead.close_frames, gripper_release_lead_frames=lead.release_frames,
        fitted_on={**(provenance or {}), "episodes": [ep.index for ep in train],
                   "frames": int(sum(len(ep.pos_m) for ep in train)), "position_noise_m": cfg.position_noise_m,
                   "rotation_noise_deg": cfg.rotation_noise_deg,
                   # each lead's profile with the other at its best
                   "gripper_agreement_by_lead": {str(c): round(v, 4) for (c, r), v in grid.items()
                                                 if r == lead.release_frames},
                   "gripper_agreement_by_release_lead": {str(r): round(v, 4) for (c, r), v in grid.items()
                                                         if c == lead.close_frames}},
        held_out=held_out)


def fit_action_model(cfg: FitActionModelConfig) -> dict:
    episodes = read_td_episodes(cfg.td_root, cfg.repo_id)
    n = len(episodes)
    n_held = 0 if n < 2 or cfg.held_out_fraction == 0 else max(1, int(round(cfg.held_out_fraction * n)))
    held = {int(i) for i in np.random.default_rng(cfg.seed).permutation(n)[:n_held]}
    train = [ep for i, ep in enumerate(episodes) if i not in held]
    test = [ep for i, ep in enumerate(episodes) if i in held]
    model = fit_model(train, test, cfg, {"td_root": str(cfg.td_root.resolve())})
    model.save(cfg.output)
    return {"output": str(cfg.output), "train_episodes": len(train), "held_out_episodes": len(test),
            "gripper_lead_frames": model.gripper_lead_frames,
            "gripper_release_lead_frames": model.gripper_release_lead_frames, "held_out": model.held_out}
