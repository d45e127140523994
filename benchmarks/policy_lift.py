"""A first policy experiment a CPU can run: Lift policies from TD, from HD (estimated labels) and
from HD with ground-truth labels, each evaluated on seeded Panda rollouts; success rates as JSON.

    uv run python benchmarks/policy_lift.py [--episodes=20] [--steps=2000] [--rollouts=20] [--workdir=DIR]

Chain (every step is this package's or LeRobot's own command, run as a subprocess):
1. ``generate`` Lift demonstrations: TD on the Panda, HD on the iiwa (different scene seeds);
2. ``convert``: TD with the policy views only, HD with the rig's RGB-D;
3. ``label`` the HD episodes (estimated labels) and, as the control, ``label --oracle=true``
   (the simulator's true tool states through the same label construction); ``eval-labels``;
   and once more with ``--labeller.action_lookahead_frames=k``, k = the Panda controller's lag
   measured on the TD data (commanded target vs the pose k frames later);
4. ``mix`` four training sets of ``--episodes`` episodes each: TD only, HD only (estimated),
   HD only (true labels), HD only (estimated, lag-matched actions) -- low-dimensional
   (``--images=false``);
5. ``lerobot-train`` a small diffusion policy on each (same seed, same steps);
6. ``lerobot-eval`` each on ``--rollouts`` seeded Panda rollouts (the same initial scenes
   for all three policies).

Low-dimensional variant: the policy reads ``observation.state`` (tool pose + opening) and
``observation.environment_state`` (the cube's pose), not images: an image U-Net costs about
2.7 s per training step here (STACK_NOTES), the low-dim one a fraction of that. The HD/TD
ratio is the point; it is measured, not assumed. Run time with the defaults on the 2-core
development machine: see docs/training.md (about 35 minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ENV_FLAGS = ["--env.type=robosuite_precise", "--env.task=lift", "--env.robot=panda",
             "--env.obs_type=environment_state_agent_pos", "--env.discover_packages_path=lerobot_precise_labels.envs"]


def _bin(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def _run(cmd: list[str], log: Path, threads: int | None = None) -> float:
    """Run a stage, appending its output to the log. ``threads`` pins torch/OpenMP threads:
    on 2 shared cores, two intra-op threads slowed training 10x whenever anything else ran."""
    env = dict(os.environ)
    if threads:
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    t0 = time.perf_counter()
    with open(log, "a") as f:
        f.write("\n$ " + " ".join(cmd) + "\n")
        f.flush()
        proc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}\n(see {log})")
    return time.perf_counter() - t0


def controller_lag_frames(td_root: Path, max_lag: int = 8) -> dict:
    """Frames k after which the Panda reaches its commanded target: argmin_k of the median
    |commanded position[t] - true position[t+k]| over the TD episodes (its controller's lag)."""
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    table = LeRobotDataset("local/lift_td", root=td_root).hf_dataset.with_format("numpy")
    true, cmd = np.asarray(table["audit.true_state"]), np.asarray(table["audit.commanded_action"])
    episode = np.asarray(table["episode_index"]).reshape(-1)
    median_mm = {}
    for k in range(1, max_lag + 1):
        errors = [np.linalg.norm(cmd[episode == e][:-k, :3] - true[episode == e][k:, :3], axis=1)
                  for e in np.unique(episode)]
        median_mm[k] = round(float(np.median(np.concatenate(errors)) * 1000), 2)
    return {"frames": min(median_mm, key=median_mm.get), "median_error_mm_by_lag": median_mm}


def train_config(dataset_root: Path, repo_id: str, output_dir: Path, steps: int, seed: int) -> dict:
    """The low-dim diffusion policy: a small U-Net that trains in minutes on a CPU."""
    horizon, n_obs, n_act = 16, 2, 8
    return {
        "dataset": {"repo_id": repo_id, "root": str(dataset_root)},
        "env": {"type": "robosuite_precise", "task": "lift", "robot": "panda", "fps": 20, "episode_length": 200,
                "obs_type": "environment_state_agent_pos"},
        "policy": {
            "type": "diffusion", "device": "cpu", "push_to_hub": False,
            "input_features": {"observation.environment_state": {"type": "ENV", "shape": [7]},
                               "observation.state": {"type": "STATE", "shape": [10]}},
            "output_features": {"action": {"type": "ACTION", "shape": [10]}},
            "n_obs_steps": n_obs, "horizon": horizon, "n_action_steps": n_act,
            "drop_n_last_frames": horizon - n_act - n_obs + 1,
            "down_dims": [64, 128, 256], "diffusion_step_embed_dim": 64,
            "noise_scheduler_type": "DDIM", "num_inference_steps": 10,
            "optimizer_lr": 3e-4, "scheduler_warmup_steps": 200,
        },
        "output_dir": str(output_dir), "job_name": output_dir.name, "seed": seed,
        "batch_size": 64, "num_workers": 0, "steps": steps, "env_eval_freq": 0, "save_freq": steps,
        "log_freq": 100, "save_checkpoint": True, "wandb": {"enable": False},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=20, help="demonstrations per training set")
    p.add_argument("--steps", type=int, default=2000, help="training steps per policy")
    p.add_argument("--rollouts", type=int, default=20, help="seeded Panda rollouts per policy")
    p.add_argument("--workdir", type=Path, default=None, help="keep data, checkpoints and logs here")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads for training and evaluation")
    a = p.parse_args()
    work = a.workdir or Path(tempfile.mkdtemp(prefix="policy_lift_"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "commands.log"
    cli = [_bin("lerobot-precise-labels")]
    seconds: dict[str, float] = {}
    n = a.episodes

    def once(name: str, target: Path, cmd: list[str], threads: int | None = None) -> None:
        """Run a stage unless its output exists (so an interrupted benchmark resumes)."""
        if target.exists():
            return
        seconds[name] = round(seconds.get(name, 0.0) + _run(cmd, log, threads), 1)

    once("generate", work / "lift_panda.hdf5", cli + ["generate", "--task=lift", "--robot=panda", f"--episodes={n}",
                                                      f"--seed={a.seed + 100}", f"--output={work / 'lift_panda.hdf5'}",
                                                      "--workers=2"])
    once("generate", work / "lift_iiwa.hdf5", cli + ["generate", "--task=lift", "--robot=iiwa", f"--episodes={n}",
                                                     f"--seed={a.seed + 200}", f"--output={work / 'lift_iiwa.hdf5'}",
                                                     "--workers=2"])
    once("convert", work / "td", cli + ["convert", f"--input={work / 'lift_panda.hdf5'}", f"--output_root={work / 'td'}",
                                        "--repo_id=local/lift_td", "--role=td", "--reconstruction_views=false",
                                        "--workers=2"])
    once("convert", work / "hd", cli + ["convert", f"--input={work / 'lift_iiwa.hdf5'}", f"--output_root={work / 'hd'}",
                                        "--repo_id=local/lift_hd", "--role=hd", "--workers=2"])
    once("label", work / "hd_labelled", cli + ["label", f"--input_root={work / 'hd'}",
                                               f"--output_root={work / 'hd_labelled'}", "--workers=2"])
    once("label_oracle", work / "hd_true", cli + ["label", f"--input_root={work / 'hd'}",
                                                  f"--output_root={work / 'hd_true'}", "--oracle=true"])
    lag = controller_lag_frames(work / "td")
    labelled_lag = work / f"hd_labelled_lookahead{lag['frames']}"
    once("label_lookahead", labelled_lag, cli + ["label", f"--input_root={work / 'hd'}", f"--output_root={labelled_lag}",
                                                 "--workers=2", f"--labeller.action_lookahead_frames={lag['frames']}"])
    accuracy_json = work / "hd_labelled" / "meta" / "label_accuracy.json"
    once("eval_labels", accuracy_json, cli + ["eval-labels", f"--root={work / 'hd_labelled'}", "--json=true"])
    accuracy = json.loads(accuracy_json.read_text())

    mixes = {"td": ("td", n, None, 0), "hd_estimated": (None, 0, "hd_labelled", n), "hd_true": (None, 0, "hd_true", n),
             f"hd_estimated_lookahead{lag['frames']}": (None, 0, labelled_lag.name, n)}
    results = {}
    for name, (td, n_td, hd, n_hd) in mixes.items():
        root = work / "mix" / name
        mix_cmd = cli + ["mix", f"--td_episodes={n_td}", f"--hd_episodes={n_hd}", f"--seed={a.seed}",
                         f"--output_root={root}", f"--repo_id=local/lift_{name}", "--images=false"]
        mix_cmd += [f"--td_root={work / td}"] if td else []  # a source with 0 episodes is not read
        mix_cmd += [f"--hd_root={work / hd}"] if hd else []
        once("mix", root, mix_cmd)
        out = work / "train" / name
        cfg_file = work / "train" / f"{name}.json"
        cfg_file.parent.mkdir(parents=True, exist_ok=True)
        cfg_file.write_text(json.dumps(train_config(root, f"local/lift_{name}", out, a.steps, a.seed + 1000), indent=1))
        if not (out / "checkpoints" / "last").exists():
            shutil.rmtree(out, ignore_errors=True)
        once(f"train_{name}", out, [_bin("lerobot-train"), f"--config_path={cfg_file}",
                                    "--env.discover_packages_path=lerobot_precise_labels.envs"], threads=a.threads)
        eval_dir = work / "eval" / name
        once(f"eval_{name}", eval_dir, [_bin("lerobot-eval"),
                                        f"--policy.path={out / 'checkpoints' / 'last' / 'pretrained_model'}",
                                        *ENV_FLAGS, "--env.episode_length=200", f"--eval.n_episodes={a.rollouts}",
                                        "--eval.batch_size=1", "--eval.use_async_envs=false", "--policy.device=cpu", f"--seed={a.seed + 5000}",
                                        f"--output_dir={eval_dir}"], threads=a.threads)
        info = json.loads((eval_dir / "eval_info.json").read_text())
        overall = info.get("overall") or info.get("aggregated") or {}
        results[name] = {"success_rate": round(float(overall["pc_success"]) / 100.0, 4),
                         "rollouts": a.rollouts, "training_episodes": n}
    td_rate = results["td"]["success_rate"]
    report = {
        "benchmark": "policy_lift", "variant": "low-dim (observation.state + observation.environment_state)",
        "episodes_per_training_set": n, "training_steps": a.steps, "rollouts_per_policy": a.rollouts,
        "success": results,
        "ratio_hd_estimated_over_td": round(results["hd_estimated"]["success_rate"] / td_rate, 3) if td_rate else None,
        "ratio_hd_true_over_td": round(results["hd_true"]["success_rate"] / td_rate, 3) if td_rate else None,
        "ratio_hd_estimated_lookahead_over_td": (
            round(results[f"hd_estimated_lookahead{lag['frames']}"]["success_rate"] / td_rate, 3) if td_rate else None),
        "panda_controller_lag": lag,
        "hd_label_accuracy": {k: accuracy[k] for k in ("position_error_mm", "rotation_error_deg", "opening_error_mm",
                                                       "gripper_command_agreement", "flagged_frames")},
        "seconds_per_stage": seconds, "workdir": str(work),
    }
    print(json.dumps(report, indent=1))
    (work / "policy_lift.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    main()
