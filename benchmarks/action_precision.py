"""How precisely a trained low-dim policy reproduces the demonstrator's commands, offline.

    uv run python benchmarks/action_precision.py --task=square [--workdir=runs/policy_lowdim/square]
        [--checkpoints=DIR,DIR,...] [--heldout_episodes=20] [--heldout_seed=400] [--samples=6]

A rollout says whether a policy succeeds; this says where it is imprecise, in millimetres, in
about three minutes per checkpoint (2-4 min on square's 20 held-out episodes, 2 shared cores)
instead of ten or more. On ``--heldout_episodes`` TD demonstrations from
scenes no policy trained on (generated and converted into ``<workdir>/heldout_*`` once), every
frame t >= 1 with 8 recorded actions after it is given to the policy as LeRobot's loop would
(the observations at t-1 and t), and its first action is compared with the action the
demonstrator commanded at t.

Per phase of the demonstration (read from its gripper command: ``grasp``, the
``--phase_frames`` frames before the first close; ``release``, those before the first opening
after it, where square seats the nut; ``rest``), per checkpoint:

- ``sample_xy_mm``: median / p90 of the horizontal error of one sample (what a rollout executes);
- ``mean_of_samples_xy_mm``: the error of the mean of ``--samples`` samples (the policy's bias);
- ``spread_xy_mm``: the samples' median distance from their mean (its sampling noise);

and ``linear_floor``: the same error for a least-squares linear model of the action (relative to
the tool's position) on the same observations, fitted on the policy's own training set
(``<workdir>/td``), per phase. The floor is told the phase and the policy is not, so it is a
lower bound on what these observations allow, not a competitor. Default checkpoints: every
saved step of every training under ``<workdir>/train``.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flags import parse

PHASES = ("grasp", "release", "rest")
RIDGE = 1e-4  # on features in metres and unit 6D entries; 1e-6..1e-4 gave the same held-out medians (square)


@dataclass
class ActionPrecisionConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    task: str = "square"
    workdir: Path | None = None  # a policy_lowdim.py workdir (default: runs/policy_lowdim/<task>)
    checkpoints: str = ""  # comma-separated checkpoint folders (default: every one under <workdir>/train)
    heldout_episodes: int = 20  # TD demonstrations from scenes no policy trained on
    heldout_seed: int = 400  # policy_lowdim.py generates TD from seed 100 and HD from 200
    samples: int = 6  # policy samples per frame (bias and spread)
    phase_frames: int = 20  # frames before the gripper's first close / first opening after it
    seed: int = 0  # torch seed of the sampling noise

    def __post_init__(self):
        for name in ("heldout_episodes", "samples", "phase_frames"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name}={getattr(self, name)}: must be at least 1")


def phases(gripper: np.ndarray, frames: int) -> np.ndarray:
    """Each frame's phase from one episode's gripper commands (> 0: close)."""
    closed = np.asarray(gripper) > 0
    out = np.full(len(closed), "rest", dtype=object)
    closes = np.flatnonzero(closed[1:] & ~closed[:-1]) + 1
    if closed[0]:
        closes = np.concatenate([[0], closes])
    if len(closes):
        c = int(closes[0])
        out[max(0, c - frames):c] = "grasp"
        opens = np.flatnonzero(~closed[c:]) + c
        if len(opens):
            o = int(opens[0])
            out[max(c, o - frames):o] = "release"
    return out


def features(state: np.ndarray, env: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The policy's inputs at frames ``t`` (observations at t-1 and t), plus a constant."""
    return np.concatenate([state[t], state[t - 1], env[t], env[t - 1], np.ones((len(t), 1))], axis=1)


def linear_floor(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray) -> dict:
    """Held-out horizontal error (mm) of a ridge model of ``y`` (actions relative to the tool)."""
    w = np.linalg.solve(x_train.T @ x_train + RIDGE * np.eye(x_train.shape[1]), x_train.T @ y_train)
    err = np.linalg.norm((x_test @ w - y_test)[:, :2], axis=1) * 1e3
    return _stats(err)


def _stats(err_mm: np.ndarray) -> dict:
    if len(err_mm) == 0:
        return {"median": None, "p90": None}
    return {"median": round(float(np.median(err_mm)), 2), "p90": round(float(np.percentile(err_mm, 90)), 2)}


def load_frames(root: Path, phase_frames: int) -> dict:
    """Every usable frame (t >= 1, 8 actions after it) of a low-dim dataset, with its phase."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.contract import ACTION_KEY, ENVIRONMENT_STATE_KEY, STATE_KEY

    if not (root / "meta" / "info.json").exists():
        raise SystemExit(f"{root}: not a LeRobot dataset (no meta/info.json)")
    hf = LeRobotDataset(f"local/{root.name}", root=root).hf_dataset.with_format("numpy")
    missing = [k for k in (STATE_KEY, ENVIRONMENT_STATE_KEY, ACTION_KEY) if k not in hf.column_names]
    if missing:
        raise SystemExit(f"{root}: no {', '.join(missing)} (a low-dim TD set converted by `convert` has them)")
    state = np.stack(hf[STATE_KEY]).astype(np.float64)
    env = np.stack(hf[ENVIRONMENT_STATE_KEY]).astype(np.float64)
    action = np.stack(hf[ACTION_KEY]).astype(np.float64)
    episode = np.asarray(hf["episode_index"])
    t_all, ph_all = [], []
    for e in np.unique(episode):
        idx = np.flatnonzero(episode == e)
        ph = phases(action[idx, 9], phase_frames)
        t_all.append(idx[1:-8])
        ph_all.append(ph[1:-8])
    t = np.concatenate(t_all)
    return {"state": state, "env": env, "action": action, "t": t, "phase": np.concatenate(ph_all),
            "episodes": int(len(np.unique(episode)))}


def policy_errors(checkpoint: Path, frames: dict, samples: int, seed: int) -> dict:
    """One sample's, the samples' mean's and the samples' spread's horizontal error, per phase."""
    import torch
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_precise_labels.contract import ENVIRONMENT_STATE_KEY, STATE_KEY

    model_dir = checkpoint / "pretrained_model" if (checkpoint / "pretrained_model").is_dir() else checkpoint
    if not (model_dir / "config.json").exists():
        raise SystemExit(f"{checkpoint}: not a LeRobot checkpoint (no config.json)")
    with contextlib.redirect_stdout(io.StringIO()):  # LeRobot prints "Loading weights from local directory"
        policy = DiffusionPolicy.from_pretrained(model_dir).eval()
    env_dim = policy.config.input_features[ENVIRONMENT_STATE_KEY].shape[0]
    if env_dim != frames["env"].shape[1]:
        raise SystemExit(f"{checkpoint}: trained on {env_dim} object-state values, the held-out set has "
                         f"{frames['env'].shape[1]} (another task?)")
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(model_dir))
    torch.manual_seed(seed)
    t, s, env, act = frames["t"], frames["state"], frames["env"], frames["action"]
    draws = []
    for start in range(0, len(t), 512):
        tb = t[start:start + 512]
        obs = {STATE_KEY: torch.from_numpy(np.stack([s[tb - 1], s[tb]], 1)).float(),
               ENVIRONMENT_STATE_KEY: torch.from_numpy(np.stack([env[tb - 1], env[tb]], 1)).float()}
        with torch.no_grad():
            batch = pre(obs)
            draws.append(np.stack([post(policy.predict_action_chunk(batch))[:, 0, :3].numpy()
                                   for _ in range(samples)]))
    xyz = np.concatenate(draws, axis=1)  # (samples, frames, 3)
    target = act[t, :3]
    mean = xyz.mean(0)
    one = np.linalg.norm(xyz[0, :, :2] - target[:, :2], axis=1) * 1e3
    biased = np.linalg.norm(mean[:, :2] - target[:, :2], axis=1) * 1e3
    spread = np.linalg.norm(xyz[..., :2] - mean[None, :, :2], axis=2).mean(0) * 1e3
    out = {}
    for ph in PHASES:
        m = frames["phase"] == ph
        out[ph] = {"frames": int(m.sum()), "sample_xy_mm": _stats(one[m]),
                   "mean_of_samples_xy_mm": _stats(biased[m]), "spread_xy_mm": _stats(spread[m])}
    return out


def _default_checkpoints(workdir: Path) -> list[Path]:
    found = sorted(p for p in (workdir / "train").glob("*/checkpoints/[0-9]*") if p.is_dir())
    if not found:
        raise SystemExit(f"{workdir / 'train'}: no checkpoints (train with benchmarks/policy_lowdim.py first)")
    return found


def _heldout_set(a: ActionPrecisionConfig, work: Path) -> Path:
    """Generate and convert the held-out TD episodes once, as policy_lowdim.py does its TD set."""
    from policy_lowdim import run_logged, td_lowdim_stages

    name = f"heldout_td{a.heldout_episodes}_seed{a.heldout_seed}"
    root = work / name
    for target, cmd in td_lowdim_stages(a.task, a.heldout_episodes, a.heldout_seed, work / f"{name}.hdf5", root,
                                        f"local/{name}", workers=1):
        if not target.exists():
            run_logged(cmd, work / f"{name}.log")
    return root


def main() -> None:
    a = parse(ActionPrecisionConfig, quiet=False)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from flags import quiet_libraries

    quiet_libraries()
    import torch

    torch.set_num_threads(1)
    work = a.workdir or Path("runs/policy_lowdim") / a.task
    checkpoints = [Path(c) for c in a.checkpoints.split(",") if c] or _default_checkpoints(work)
    for c in checkpoints:
        if not c.is_dir():
            raise SystemExit(f"--checkpoints: {c} does not exist")
    heldout = load_frames(_heldout_set(a, work), a.phase_frames)
    train = load_frames(work / "td", a.phase_frames)
    floor = {}
    for ph in PHASES:
        tr, te = train["phase"] == ph, heldout["phase"] == ph
        if tr.sum() and te.sum():
            def xy(f, m):
                t = f["t"][m]
                return features(f["state"], f["env"], t), f["action"][t, :3] - f["state"][t, :3]
            floor[ph] = linear_floor(*xy(train, tr), *xy(heldout, te))
    result = {"task": a.task, "heldout_episodes": heldout["episodes"], "heldout_seed": a.heldout_seed,
              "train_episodes": train["episodes"], "samples": a.samples, "phase_frames": a.phase_frames,
              "linear_floor_xy_mm": floor, "checkpoints": {}}
    from tqdm import tqdm

    for c in tqdm(checkpoints, desc="checkpoints", unit="ckpt"):
        result["checkpoints"][str(c)] = policy_errors(c, heldout, a.samples, a.seed)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
