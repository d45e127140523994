"""HD against TD where it counts: low-dim diffusion policies trained on each, evaluated on the Panda.

    uv run python benchmarks/policy_lowdim.py --task=lift [--td_episodes=50] [--small_td_episodes=10]
        [--steps=4000] [--eval_every=1000] [--rollouts=50] [--heldout_rollouts=0|N|N,M,...]
        [--workdir=runs/policy_lowdim/lift]

Training sets (every one trained with the same seed, steps and network, and evaluated on the
same ``--rollouts`` seeded Panda scenes at the task's own horizon):

- ``td``: ``--td_episodes`` TD demonstrations (Panda, commanded setpoints as actions);
- ``hd_next_pose_1``: as many HD demonstrations (iiwa), estimated labels, the paper's rule;
- ``hd_best``: the same HD demonstrations, estimated labels, ``--best_rule`` (default: the
  labeller's default rule, chosen by benchmarks/executability.py);
- ``hd_best_oracle``: the same with the simulator's true poses (``label --oracle=true``): it
  differs from ``hd_best`` only by the estimation error;
- ``td_small``: ``--small_td_episodes`` TD demonstrations alone;
- ``td_small_hd_best``: those TD demonstrations + all HD demonstrations (``hd_best`` labels).

Chain (this package's and LeRobot's own commands, as subprocesses): ``generate`` (TD and HD
from different scene seeds; evaluation scenes are a third set), ``convert``, ``label``,
``mix --images=false``, ``lerobot-train`` with evaluation every ``--eval_every`` steps (the
curve; the last evaluation is the row's result), all logged to ``<workdir>/train/<run>.log``
so ``lerobot-precise-labels report`` reads them too. Two trainings run at a time, each on one
torch thread. Every stage is skipped when its output exists, so an interrupted run resumes; an
interrupted training resumes from its last checkpoint (every 2,000 steps and at each evaluation).

Output: JSON with success rates and Wilson 95% intervals per set, each set's outcome per
evaluation scene (``success_by_scene``, seed order), HD/TD ratios, whether each comparison the
issue asks about is separated by the intervals and, scene by scene, an exact sign test
(``paired_scenes``: every set is evaluated on the same seeded scenes) and the success-rate
difference's 95% interval (``difference_ci95``, paired), success against training step,
seconds per stage, and the data-loading share of a training step (medians of LeRobot's ``data_s`` /
``updt_s`` from the training log). A curves PNG is written by the report command, and
``scenes.png`` shows every set's outcome per scene.

``--heldout_rollouts=N`` then runs ``lerobot-eval`` on each set's final checkpoint over N more
scenes (the seeds after the training-time evaluation's). Every set and comparison gets a
``heldout`` list, one entry per block, with the same tests on each block's scenes alone: a replication on scenes that no choice of
steps, sets or sizes was made on, so a difference first seen in the training-time evaluation
can be confirmed or not without testing the same scenes twice. ``--heldout_rollouts=100,400``
adds a second, larger block after the first (seeds 1150-1549 on lift), tested on its own too:
a later replication that leaves the first block's scenes and results as they were.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from flags import parse
from intervals import paired_difference, paired_sign_test, wilson
from stagebook import StageBook

from lerobot_precise_labels.sim.task_facts import all_task_facts, task_facts
from lerobot_precise_labels.training import NORMALIZATION_MAPPING

# Per task (its module's FACTS["policy"], read without the simulator: sim/task_facts.py): TD (and
# HD) demonstrations, training steps, U-Net widths, evaluation interval. The aim
# is a TD policy that clears 80%: under that, the reference arm cannot tell a shortfall of the HD
# labels from one of the policy. Each sized task has the configuration that first cleared it.
# square and stack train the U-Net 32/64/128 because a training step is compute-bound and this
# network's step is about 3x faster than 64/128/256's; lift's short episodes leave time for the
# larger one. How each entry was found, run by run: docs/results/2026-12-20-policy_lowdim_sizing.md.
TASK_DEFAULTS = {t: asdict(f.policy) for t, f in all_task_facts().items() if f.policy is not None}


# a checkpoint at least this often (and at every evaluation): a training killed with the session
# resumes from at most this many steps back, not from its last evaluation
SAVE_EVERY_STEPS = 2000
LABEL_ACCURACY_KEYS = ("position_error_mm", "rotation_error_deg", "gripper_command_agreement", "flagged_frames")


def canonical_task(name: str) -> str:
    """The registry's id of ``name`` (``stack_d0`` -> ``stack``); an unknown name as it is, for
    the flag checks to refuse by name."""
    try:
        return task_facts(name).task_id
    except KeyError:
        return name.strip().lower()


def _bin(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def run_logged(cmd: list[str], log: Path, threads: int | None = None) -> float:
    """Seconds that ``cmd`` ran, its output appended to ``log``; a failure names the command and the log."""
    env = dict(os.environ)
    if threads:  # two intra-op threads on 2 shared cores slowed training 10x when anything else ran
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    t0 = time.perf_counter()
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as f:
        f.write("\n$ " + " ".join(cmd) + "\n")
        f.flush()
        proc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}\n(see {log})")
    return time.perf_counter() - t0


def td_lowdim_stages(task: str, episodes: int, seed: int, hdf5: Path, root: Path, repo_id: str,
                     workers: int = 2) -> list[tuple[Path, list[str]]]:
    """(output, command) of generating TD demonstrations on the Panda and converting them for a
    low-dim policy (no video at all); a conversion interrupted before its end resumes."""
    cli = [_bin("lerobot-precise-labels")]
    return [(hdf5, cli + ["generate", f"--task={task}", "--robot=panda", f"--episodes={episodes}", f"--seed={seed}",
                          f"--output={hdf5}", f"--workers={workers}"]),
            (root, cli + ["convert", f"--input={hdf5}", f"--output_root={root}", f"--repo_id={repo_id}", "--role=td",
                          "--reconstruction_views=false", "--policy_views=false", f"--workers={workers}",
                          f"--resume={root.with_name(root.name + '.partial').exists()}"])]


def train_config(task: str, horizon_steps: int, env_dim: int, dataset_root: Path, repo_id: str, output_dir: Path,
                 a) -> dict:
    """The low-dim diffusion policy: a small U-Net that trains in minutes on a CPU."""
    horizon, n_obs, n_act = 16, 2, 8
    return {
        "dataset": {"repo_id": repo_id, "root": str(dataset_root)},
        "env": {"type": "robosuite_precise", "task": task, "robot": "panda", "fps": 20,
                "episode_length": horizon_steps, "obs_type": "environment_state_agent_pos"},
        "eval": {"n_episodes": a.rollouts, "batch_size": a.eval_batch, "use_async_envs": False},
        "policy": {
            "type": "diffusion", "device": "cpu", "push_to_hub": False,
            "input_features": {"observation.environment_state": {"type": "ENV", "shape": [env_dim]},
                               "observation.state": {"type": "STATE", "shape": [10]}},
            "output_features": {"action": {"type": "ACTION", "shape": [10]}},
            "n_obs_steps": n_obs, "horizon": horizon, "n_action_steps": n_act,
            "drop_n_last_frames": horizon - n_act - n_obs + 1,
            "down_dims": list(a.down_dims), "diffusion_step_embed_dim": 64,
            "noise_scheduler_type": "DDIM", "num_inference_steps": 10,
            "optimizer_lr": 3e-4, "scheduler_warmup_steps": 200,
            "normalization_mapping": dict(NORMALIZATION_MAPPING),  # the objects' poses too (training/__init__.py)
        },
        "output_dir": str(output_dir), "job_name": output_dir.name, "seed": a.seed + 1000,
        "batch_size": 64, "num_workers": 0, "steps": a.steps, "env_eval_freq": a.eval_every,
        "save_freq": min(a.eval_every, SAVE_EVERY_STEPS), "log_freq": 100, "save_checkpoint": True, "wandb": {"enable": False},
    }


_EVAL_AT = re.compile(r"Eval policy at step (\d+)")
_SUCCESS = re.compile(r"'pc_success': ([-+0-9.eE]+)")
_TIMES = re.compile(r"updt_s:([0-9.]+) data_s:([0-9.]+)")
# LeRobot's training loop logs each evaluation's per-task metrics (``Suite per_task aggregated``),
# with one success flag per rollout in seed order: the scene-by-scene outcomes of a paired test
# (Python bools: lerobot_eval builds the list with Tensor.tolist())
_EPISODE_SUCCESSES = re.compile(r"'successes': \[([^\]]*)\]")
_FLAG = re.compile(r"True|False")


def same_training(a: dict, b: dict) -> bool:
    """Whether two training configs are the same run's: equal but for where the run and its
    dataset are (a workdir given relative from one folder and absolute from another is the same
    workdir; the run's name is in both paths already) and how often it is saved."""
    def placeless(c: dict) -> dict:
        c = json.loads(json.dumps(c))
        c.pop("output_dir", None)
        c.pop("save_freq", None)  # how often it is saved does not change what is trained
        c.get("dataset", {}).pop("root", None)
        return c

    return placeless(a) == placeless(b)


def parse_log(log: Path) -> dict:
    """Evaluations (step -> success %, and step -> per-rollout success in seed order) and the
    median update / data-loading seconds per step."""
    text = log.read_text() if log.exists() else ""
    curve, episodes, step = {}, {}, None
    for line in text.splitlines():
        if m := _EVAL_AT.search(line):
            step = int(m.group(1))
        elif step is not None and "Suite per_task aggregated" in line:
            episodes[step] = [flag == "True" for group in _EPISODE_SUCCESSES.findall(line)
                              for flag in _FLAG.findall(group)]
        elif step is not None and "Suite overall aggregated" in line and (m := _SUCCESS.search(line)):
            curve[step] = float(m.group(1))
            step = None
    # medians over the log lines (each a mean over log_freq steps): a run paused or slowed for a
    # while (another job on the cores) moves a mean, not the median
    times = [(float(u), float(d)) for u, d in _TIMES.findall(text)]
    updt = statistics.median(t[0] for t in times) if times else None
    data = statistics.median(t[1] for t in times) if times else None
    return {"curve": curve, "episodes": episodes, "update_s_per_step": updt, "data_s_per_step": data}


def trained_steps(output_dir: Path) -> int:
    """Steps of a LeRobot training run's last checkpoint (0: none yet)."""
    f = output_dir / "checkpoints" / "last" / "training_state" / "training_step.json"
    return int(json.loads(f.read_text())["step"]) if f.exists() else 0


def heldout_blocks(first_seed: int, sizes: tuple[int, ...]) -> list[tuple[int, int]]:
    """(first seed, size) of each held-out block: consecutive seed ranges from ``first_seed``."""
    blocks = []
    for size in sizes:
        blocks.append((first_seed, size))
        first_seed += size
    return blocks


HELDOUT_SOURCE = "evaluated_weights.json"  # beside lerobot-eval's eval_info.json: which weights it ran


def _heldout_source(checkpoint: Path) -> dict:
    weights = hashlib.sha256((checkpoint / "model.safetensors").read_bytes()).hexdigest()
    return {"checkpoint": str(checkpoint), "model_sha256": weights}


def heldout_done(checkpoint: Path, dest: Path) -> bool:
    """Whether ``dest`` holds a finished evaluation of these very weights (see :func:`heldout_eval`)."""
    info_file, source_file = dest / "eval_info.json", dest / HELDOUT_SOURCE
    return (info_file.exists() and source_file.exists()
            and json.loads(source_file.read_text()) == _heldout_source(checkpoint))


def heldout_eval(checkpoint: Path, env: dict, first_seed: int, rollouts: int, batch: int, dest: Path,
                 log: Path) -> tuple[list[bool], float | None]:
    """Per-scene success of ``lerobot-eval`` on ``checkpoint`` for the ``rollouts`` scenes from
    seed ``first_seed`` (in seed order), run once into ``dest``. It is rerun when it was
    interrupted (lerobot-eval writes ``eval_info.json`` last) or when it evaluated other weights
    (a set retrained since: ``HELDOUT_SOURCE`` holds the weights' sha256). Also returns the
    seconds the evaluation ran (None: a finished one was read)."""
    info_file, source_file = dest / "eval_info.json", dest / HELDOUT_SOURCE
    source = _heldout_source(checkpoint)
    ran_s = None
    if not heldout_done(checkpoint, dest):
        shutil.rmtree(dest, ignore_errors=True)
        cmd = [_bin("lerobot-eval"), f"--policy.path={checkpoint}", *(f"--env.{k}={v}" for k, v in env.items()),
               f"--eval.n_episodes={rollouts}",
               f"--eval.batch_size={batch}", "--eval.use_async_envs=false", "--policy.device=cpu",
               f"--seed={first_seed}", f"--output_dir={dest}"]
        ran_s = run_logged(cmd, log, threads=1)
        source_file.write_text(json.dumps(source, indent=1))
    info = json.loads(info_file.read_text())
    # lerobot-eval seeds rollout i with first_seed + i (eval_policy: start_seed + batch_ix * n_envs)
    scenes = [bool(ok) for task in info.get("per_task", []) for ok in task["metrics"]["successes"]]
    if len(scenes) != rollouts or info["overall"]["n_episodes"] != rollouts:
        raise SystemExit(f"{info_file}: {len(scenes)} rollouts listed, {rollouts} expected; delete {dest} to rerun it")
    if round(100.0 * sum(scenes) / rollouts, 6) != round(info["overall"]["pc_success"], 6):
        raise SystemExit(f"{info_file}: {sum(scenes)} successes listed, but pc_success {info['overall']['pc_success']}")
    return scenes, ran_s


def plot_scenes(results: dict, path: Path) -> None:
    """One row per set, one cell per evaluation scene (seed order): the final evaluation's
    scenes, then the held-out ones; green a success, red a failure. A paired comparison is
    the columns where two rows differ."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [n for n, r in results.items() if r["success_by_scene"]]
    if not names:
        return
    blocks = [("final evaluation", lambda r: r["success_by_scene"])]
    for b in range(max(len(results[n]["heldout"]) for n in names)):
        seeds = next(results[n]["heldout"][b]["seeds"] for n in names if len(results[n]["heldout"]) > b)
        blocks.append((f"held-out scenes (lerobot-eval, seeds {seeds[0]}-{seeds[1]})",
                       lambda r, b=b: r["heldout"][b]["success_by_scene"] if len(r["heldout"]) > b else ""))
    widths = [max(len(get(results[n])) for n in names) for _, get in blocks]
    # 0.09 in a scene, and at most 30 in in all (lift's 50 + 100 + 400 scenes: 0.05 in, 6 px a scene)
    fig, axes = plt.subplots(1, len(blocks), figsize=(min(30.0, 2 + 0.09 * sum(widths)), 0.8 + 0.32 * len(names)),
                             squeeze=False, gridspec_kw={"width_ratios": widths})
    colours = matplotlib.colors.ListedColormap(["#d9d9d9", "#d7301f", "#1a9850"])  # not run, failure, success
    for ax, (title, get), width in zip(axes[0], blocks, widths, strict=True):
        grid = np.zeros((len(names), width))
        for i, n in enumerate(names):
            row = get(results[n])
            grid[i, :len(row)] = [2 if c == "1" else 1 for c in row]
        ax.imshow(grid, cmap=colours, vmin=0, vmax=2, aspect="auto", interpolation="nearest")
        counts = [f"{get(results[n]).count('1')}/{len(get(results[n]))}" for n in names]
        ax.set_yticks(range(len(names)))  # the set's name once, on the first block
        ax.set_yticklabels([f"{n} ({c})" for n, c in zip(names, counts, strict=True)] if ax is axes[0][0] else counts)
        ax.set_xlabel("scene (seed order)")
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _check_hd_start(path: Path, expected: str) -> None:
    """Refuse to resume a workdir whose HD file was generated with another start pose."""
    import h5py

    with h5py.File(path, "r") as f:
        env_kwargs = json.loads(f["data"].attrs["env_args"])["env_kwargs"]
    has = "start_tool_pose" in env_kwargs
    if has != (expected != "own"):
        raise SystemExit(f"{path}: generated with{'' if has else 'out'} start_tool_pose, but "
                         f"--hd_start_at_home_of={expected}; use another --workdir")


@dataclass
class PolicyLowdimConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    task: str = "lift"  # one of TASK_DEFAULTS
    td_episodes: int | None = None  # TD (and HD) demonstrations per full set (default: the task's)
    small_td_episodes: int = 10  # TD demonstrations of the small sets (td_small, td_small_hd_best)
    # HD demonstrations of td_small_hd_best (default: --td_episodes). More than --td_episodes
    # generates that many HD demonstrations, and the HD-only sets train on the first
    # --td_episodes of them (the paper's "50 TD + 400 HD" row beside its "200 HD" row)
    mix_hd_episodes: int | None = None
    steps: int | None = None  # training steps per policy (default: the task's)
    down_dims: str | None = None  # U-Net widths, e.g. 64,128,256 (default: the task's)
    eval_every: int | None = None  # evaluate (and checkpoint) every this many steps (default: the task's, or steps/4)
    rollouts: int = 50  # seeded Panda rollouts per evaluation
    # after training, lerobot-eval runs each set's final checkpoint on this many further scenes
    # (the seeds after the training-time evaluation's, never seen by any set): an independent
    # replication of every comparison, reported beside the training-time one (0: none).
    # Comma-separated sizes are consecutive blocks, each tested on its own: 100,400 is seeds
    # 1050-1149, then 1150-1549 (a later, larger replication that leaves the first one as it was)
    heldout_rollouts: str = "0"
    eval_batch: int = 10  # rollouts simulated together (sync vector env)
    best_rule: str | None = None  # action rule of the hd_best rows (default: the labeller's)
    # training sets, trained in this order, --parallel at a time; comma-separated
    sets: str = "td,hd_best,hd_next_pose_1,td_small_hd_best,td_small,hd_best_oracle"
    parallel: int = 2  # trainings at a time (one torch thread each)
    # HD episodes start with the tool at this arm's home tool pose ('own': the iiwa's home)
    hd_start_at_home_of: str = "panda"
    workdir: Path | None = None  # default: runs/policy_lowdim/<task>
    seed: int = 0  # training seed and episode pick, the same for every set

    def __post_init__(self):
        self.task = canonical_task(self.task)
        if self.task not in TASK_DEFAULTS:
            raise ValueError(f"--task={self.task}: choose from {', '.join(sorted(TASK_DEFAULTS))}")
        self.heldout_sizes()

    def heldout_sizes(self) -> tuple[int, ...]:
        """The held-out blocks' sizes, in seed order (empty: none)."""
        text = str(self.heldout_rollouts).strip()
        try:
            sizes = tuple(int(x) for x in text.split(","))
        except ValueError:
            sizes = ()
        if sizes == (0,):
            return ()
        if not sizes or min(sizes) < 1:
            raise ValueError(f"--heldout_rollouts={text}: numbers of scenes, comma-separated blocks "
                             "(e.g. 100 or 100,400), 0 for none")
        return sizes


@dataclass(frozen=True)
class SetSpec:
    """What a training set holds: its TD part (source, size) and its HD part (labels, size)."""

    td: str | None  # "full" (--td_episodes) or "small" (--small_td_episodes)
    hd: str | None  # key of Plan.labelled, or None
    hd_size: str | None = None  # "full" (--td_episodes) or "mix" (--mix_hd_episodes)


SETS = {"td": SetSpec("full", None), "hd_next_pose_1": SetSpec(None, "next_pose_1", "full"),
        "hd_best": SetSpec(None, "best", "full"), "hd_best_oracle": SetSpec(None, "best_oracle", "full"),
        "td_small": SetSpec("small", None), "td_small_hd_best": SetSpec("small", "best", "mix")}


@dataclass(frozen=True)
class Plan:
    """A run's resolved sizes and paths: every output a set or stage writes is named here."""

    config: PolicyLowdimConfig  # with the task's defaults filled in (the user's config is not changed)
    work: Path
    sets: tuple[str, ...]
    n: int  # TD (and HD-only) demonstrations
    k: int  # TD demonstrations of the small sets
    n_mix_hd: int  # HD demonstrations of td_small_hd_best
    labelled: dict
    # the HD data is one file of every demonstration the sets need (a workdir made so before the
    # second block existed), not the first block and the next
    single_hd_file: bool = False

    @property
    def n_hd_data(self) -> int:
        """HD demonstrations generated, converted and labelled (those the chosen sets need)."""
        sizes = [self.n_mix_hd if SETS[s].hd_size == "mix" else self.n for s in self.sets if SETS[s].hd]
        return max(sizes, default=self.n)

    @property
    def hd_blocks(self) -> tuple[int, ...]:
        """Demonstrations of each HD block, in generation order: the first N (hd.*, what the
        HD-only sets train on) and the ones after them (hd_more.*, generated by continuing the
        first file), so the HD-only rows train while the second block is made, and a mix of
        more HD is added to a finished table without redoing its data."""
        if self.single_hd_file or self.n_hd_data <= self.n:
            return (self.n_hd_data,)
        return (self.n, self.n_hd_data - self.n)

    def mix_args(self, name: str) -> tuple[str | None, int, list[Path], int, str]:
        """(TD source folder, TD episodes, HD sources, HD episodes, pick) of set ``name``'s mix."""
        spec = SETS[name]
        n_td = {"full": self.n, "small": self.k, None: 0}[spec.td]
        n_hd = {"full": self.n, "mix": self.n_mix_hd, None: 0}[spec.hd_size]
        first = self.hd_blocks[0]
        # an HD-only set of a larger first block takes its first demonstrations, the same ones
        # whatever the mix row's size
        pick = "first" if spec.td is None and n_hd < first else "seeded"
        roots = [self.labelled[spec.hd]] if spec.hd else []
        if spec.hd == "best" and n_hd > first:
            roots.append(self.labelled["best_more"])
        return ("td" if spec.td else None, n_td, roots, n_hd, pick)

    @property
    def runs(self) -> dict[str, str]:
        """Each chosen set's run name: its mix, training and held-out folders are named by it."""
        t, out = self.config.task, {}
        for name in self.sets:
            _, n_td, _, n_hd, _ = self.mix_args(name)
            plain = name in ("td", "td_small", "td_small_hd_best")
            out[name] = f"{t}_{n_td}td_{n_hd}hd" + ("" if plain else f"_{name}")
        return out


def resolve(a: PolicyLowdimConfig) -> Plan:
    """The task's defaults for what ``a`` leaves unset, the chosen sets, and the workdir's paths."""
    from lerobot_precise_labels.labelling.rules import DEFAULT_RULE, ActionRuleConfig

    sizing = TASK_DEFAULTS[a.task]
    steps = a.steps or sizing["steps"]
    down_dims = tuple(int(w) for w in a.down_dims.split(",")) if isinstance(a.down_dims, str) else (
        a.down_dims or sizing["down_dims"])
    eval_every = a.eval_every or (sizing["eval_every"] if steps == sizing["steps"] else max(1, steps // 4))
    resolved = replace(a, steps=steps, down_dims=down_dims, eval_every=eval_every)
    n = a.td_episodes or sizing["demos"]
    chosen = tuple(s for s in a.sets.split(",") if s)
    unknown = set(chosen) - set(SETS)
    if unknown:
        raise SystemExit(f"unknown --sets {sorted(unknown)}; choose from {', '.join(SETS)}")
    work = a.workdir or Path("runs/policy_lowdim") / a.task
    best = a.best_rule or DEFAULT_RULE
    if best not in ActionRuleConfig.get_known_choices():
        raise SystemExit(f"unknown --best_rule={best!r}; the registered action rules are "
                         f"{', '.join(ActionRuleConfig.get_known_choices())}")
    labelled = {"next_pose_1": work / "hd_next_pose_1", "best": work / f"hd_{best}",
                "best_oracle": work / f"hd_{best}_oracle", "best_more": work / f"hd_more_{best}"}
    plan = Plan(resolved, work, chosen, n, a.small_td_episodes, a.mix_hd_episodes or n, labelled)
    hd_file = work / "hd.hdf5"
    if plan.n_hd_data > n and hd_file.exists() and _demo_count(hd_file) >= plan.n_hd_data:
        plan = replace(plan, single_hd_file=True)
    return plan


def _demo_count(path: Path) -> int:
    import h5py

    with h5py.File(path, "r") as f:
        return len([k for k in f["data"] if k.startswith("demo_")])


def _check_episodes(path: Path, needed: int) -> None:
    """Refuse an HD file with fewer demonstrations than the chosen sets need (a workdir made for
    smaller sets): generating more would change which demonstrations the finished sets saw."""
    have = _demo_count(path)
    if have < needed:
        raise SystemExit(f"{path}: {have} demonstrations, the chosen sets need {needed}; extend it with "
                         f"`lerobot-precise-labels generate ... --episodes={needed} --resume=true` and delete the "
                         f"HD datasets made from it, or use another --workdir")


def main() -> None:
    run_sets(parse(PolicyLowdimConfig))


def run_sets(a: PolicyLowdimConfig) -> dict:
    """Prepare the data, train and evaluate ``a.sets``; returns (and writes) the benchmark's JSON."""
    from lerobot_precise_labels.labelling.rules import DEFAULT_RULE, ActionRuleConfig
    from lerobot_precise_labels.sim.object_state import environment_state_dim
    from lerobot_precise_labels.sim.tasks import get_task

    plan = resolve(a)
    a = plan.config
    n, k, best = plan.n, plan.k, a.best_rule or DEFAULT_RULE
    spec = get_task(a.task)
    env_dim = environment_state_dim(spec.task_id)
    work = plan.work
    work.mkdir(parents=True, exist_ok=True)
    log = work / "commands.log"
    book = StageBook(work)
    cli = [_bin("lerobot-precise-labels")]
    seconds: dict[str, float] = {}

    def once(name: str, target: Path, cmd: list[str], threads: int | None = None, stage_log: Path | None = None):
        if target.exists():
            book.mark_done(name)
            return
        if cmd[1] == "label" and target.with_name(target.name + ".partial").exists():
            cmd = [*cmd, "--resume=true"]  # an interrupted labelling run continues
        with book.stage(name):
            seconds[name] = round(seconds.get(name, 0.0) + run_logged(cmd, stage_log or log, threads), 1)

    t = a.task
    chosen = plan.sets
    labelled = plan.labelled

    def td_data() -> None:
        for stage, (target, cmd) in zip(("td.generate", "td.convert"),
                                        td_lowdim_stages(t, n, a.seed + 100, work / "td.hdf5", work / "td",
                                                         f"local/{t}_td"), strict=True):
            once(stage, target, cmd)

    accuracy: dict = {}

    hd_start = [] if a.hd_start_at_home_of == "own" else [f"--start_at_home_of={a.hd_start_at_home_of}"]

    def hd_block(prefix: str, episodes: int, extra: list[str]) -> None:
        """Generate and convert one block of HD demonstrations (``extra``: generate's flags)."""
        hdf5 = work / f"{prefix}.hdf5"
        once(f"{prefix}.generate", hdf5, cli + ["generate", f"--task={t}", "--robot=iiwa", f"--episodes={episodes}",
                                               f"--seed={a.seed + 200}", f"--output={hdf5}", "--workers=2",
                                               f"--resume={hdf5.with_name(hdf5.name + '.partial').exists()}",
                                               *hd_start, *extra])
        _check_hd_start(hdf5, a.hd_start_at_home_of)
        _check_episodes(hdf5, episodes)
        once(f"{prefix}.convert", work / prefix, cli + [
            "convert", f"--input={hdf5}", f"--output_root={work / prefix}", f"--repo_id=local/{t}_{prefix}", "--role=hd",
            "--workers=2", "--policy_views=false", f"--resume={(work / f'{prefix}.partial').exists()}"])

    model = work / "action_model.json"
    fitted = ActionRuleConfig.get_choice_class(best).needs_action_model
    rule_flags = {"next_pose_1": ["--labeller.action.type=next_pose", "--labeller.action.frames=1"],
                  best: [f"--labeller.action.type={best}"] + ([f"--labeller.action.model={model}"] if fitted else [])}

    def label_block(prefix: str, dest: Path, into: dict) -> None:
        """Label one converted HD block with the best rule and score it (``eval-labels``) into ``into``."""
        once(f"{prefix}.label.{best}", dest, cli + ["label", f"--input_root={work / prefix}", f"--output_root={dest}",
                                                   "--workers=2", *rule_flags[best]])
        accuracy_json = dest / "meta" / "label_accuracy.json"
        once(f"{prefix}.eval_labels", accuracy_json, cli + ["eval-labels", f"--root={dest}", "--json=true"])
        into.update(json.loads(accuracy_json.read_text()))

    def hd_data() -> None:
        hd_block("hd", plan.hd_blocks[0], [])
        if fitted:
            once("hd.fit_action_model", model, cli + ["fit-action-model", f"--td_root={work / 'td'}",
                                                      f"--output={model}"])
        # the best rule's `label` run tracks the tool; the next_pose_1 labels reuse its poses
        # (`label --poses_from`), so the two datasets hold the same estimated poses and differ only
        # in their actions, and the tracking is paid once
        label_block("hd", labelled["best"], accuracy)
        if "hd_next_pose_1" in chosen:
            once("hd.label.next_pose_1", labelled["next_pose_1"],
                 cli + ["label", f"--input_root={work / 'hd'}", f"--output_root={labelled['next_pose_1']}",
                        f"--poses_from={labelled['best']}", *rule_flags["next_pose_1"]])
        if "hd_best_oracle" in chosen:
            once("hd.label.oracle", labelled["best_oracle"], cli + ["label", f"--input_root={work / 'hd'}",
                                                                    "--oracle=true",
                                                                    f"--output_root={labelled['best_oracle']}",
                                                                    *rule_flags[best]])

    def hd_more_data() -> None:
        """The second block: the demonstrations after the first file's, labelled by the same rule."""
        hd_ready.result()  # it continues the first block's file (and its action model)
        hd_block("hd_more", plan.hd_blocks[1], [f"--continue_from={work / 'hd.hdf5'}"])
        label_block("hd_more", labelled["best_more"], accuracy_more)

    accuracy_more: dict = {}

    # TD data first (every TD set waits for it); the HD data (the costly depth conversion and
    # the tracking) is made beside the TD-only trainings, which start as soon as their data exists
    td_data()
    data_pool = ThreadPoolExecutor(max_workers=1)
    hd_ready = data_pool.submit(hd_data) if any(SETS[s].hd for s in chosen) else None
    # the second block after the first (one data job at a time): the HD-only sets train meanwhile
    hd_more_ready = data_pool.submit(hd_more_data) if len(plan.hd_blocks) > 1 else None

    def arm(name: str) -> dict:
        run, (td, n_td, hd, n_hd, pick) = plan.runs[name], plan.mix_args(name)
        if SETS[name].hd:
            hd_ready.result()  # re-raises the HD data's failure in every set that needs it
        if len(hd) > 1:
            hd_more_ready.result()
        root = work / "mix" / run
        mix_cmd = cli + ["mix", f"--td_episodes={n_td}", f"--hd_episodes={n_hd}", f"--seed={a.seed}",
                         f"--output_root={root}", f"--repo_id=local/{run}", "--images=false"]
        mix_cmd += [f"--pick={pick}"] if pick != "seeded" else []
        mix_cmd += [f"--td_root={work / td}"] if td else []
        mix_cmd += [f"--hd_root={hd[0]}"] if hd else []
        mix_cmd += [f"--more_hd_roots=[{','.join(map(str, hd[1:]))}]"] if len(hd) > 1 else []
        once(f"mix.{run}", root, mix_cmd, stage_log=work / "train" / f"{run}.mix.log")
        out = work / "train" / run
        cfg_file = work / "train" / f"{run}.json"
        config = json.loads(json.dumps(train_config(t, spec.horizon_steps, env_dim, root, f"local/{run}", out, a)))
        done_steps = trained_steps(out)
        trained = done_steps >= a.steps
        if done_steps and cfg_file.exists() and not same_training(json.loads(cfg_file.read_text()), config):
            # a run of other settings (e.g. --steps) must not be reported or resumed as this one
            raise SystemExit(f"{out} was trained with another configuration than {cfg_file} would now hold "
                             f"(steps, evaluation or data); delete {out} to retrain it, or pass the flags it used")
        cfg_file.write_text(json.dumps(config, indent=1))
        train_log = work / "train" / f"{run}.log"
        if not trained:
            if done_steps:  # an interrupted training goes on from its last checkpoint (SAVE_EVERY_STEPS)
                cmd = [_bin("lerobot-train"), f"--config_path={out / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}",
                       "--resume=true"]
            else:
                shutil.rmtree(out, ignore_errors=True)
                train_log.unlink(missing_ok=True)
                cmd = [_bin("lerobot-train"), f"--config_path={cfg_file}"]
            with book.stage(f"train.{run}"):
                seconds[f"train_{name}"] = round(run_logged(cmd, train_log, threads=1), 1)
        else:
            book.mark_done(f"train.{run}")

        parsed = parse_log(train_log)
        if not parsed["curve"]:
            raise SystemExit(f"{train_log}: no evaluation found")
        last_step = max(parsed["curve"])
        rate = parsed["curve"][last_step] / 100.0
        wins = int(round(rate * a.rollouts))
        scenes = parsed["episodes"].get(last_step, [])
        if scenes and sum(scenes) != wins:
            raise SystemExit(f"{train_log}: step {last_step}: {sum(scenes)} successful rollouts listed, "
                             f"but a success rate of {rate:.0%} of {a.rollouts}")
        heldout = []
        for first, size in heldout_blocks(config["seed"] + a.rollouts, a.heldout_sizes()):
            dest = work / "heldout" / f"{run}_from{first}_n{size}"
            checkpoint = out / "checkpoints" / "last" / "pretrained_model"
            stage = f"heldout.{run}_from{first}_n{size}"
            done = heldout_done(checkpoint, dest)  # read, not run again: not a new run of the stage
            if done:
                book.mark_done(stage)
            with nullcontext() if done else book.stage(stage):
                ok, ran_s = heldout_eval(checkpoint, config["env"], first, size, a.eval_batch, dest,
                                         work / "heldout" / f"{run}.log")
            if ran_s is not None:
                seconds[f"heldout_{name}_from{first}"] = round(ran_s, 1)
            heldout.append({"step": trained_steps(out), "seeds": [first, first + size - 1], "successes": sum(ok),
                            "rollouts": len(ok), "success_rate": round(sum(ok) / len(ok), 4),
                            "wilson95": wilson(sum(ok), len(ok)),
                            "success_by_scene": "".join("1" if x else "0" for x in ok)})
        return {"run": run, "success_rate": round(rate, 4), "successes": wins, "rollouts": a.rollouts,
                "wilson95": wilson(wins, a.rollouts), "td_episodes": n_td, "hd_episodes": n_hd,
                # 1/0 per evaluation scene (seed order, the same scenes for every set)
                "success_by_scene": "".join("1" if ok else "0" for ok in scenes) or None,
                "success_by_step": {str(s): v / 100.0 for s, v in sorted(parsed["curve"].items())},
                "update_s_per_step": parsed["update_s_per_step"], "data_s_per_step": parsed["data_s_per_step"],
                "heldout": heldout}


    # the sets without HD first: a set waiting for the HD data holds a worker, and would keep a
    # TD-only set behind it from training meanwhile (--parallel=1 left a core idle for hours)
    order = sorted(chosen, key=lambda s: SETS[s].hd is not None)
    with ThreadPoolExecutor(max_workers=a.parallel) as pool:
        finished = dict(zip(order, pool.map(arm, order), strict=False))
    results = {name: finished[name] for name in chosen}
    data_pool.shutdown()

    def contrast(rx: dict, ry: dict) -> dict:
        separated = rx["wilson95"][0] > ry["wilson95"][1] or ry["wilson95"][0] > rx["wilson95"][1]
        # the sets are evaluated on the same seeded scenes, so the scene-by-scene comparison is
        # the sharper one (None: a log written before the outcomes were parsed)
        paired = difference = None
        if rx["success_by_scene"] and ry["success_by_scene"]:
            sx, sy = [c == "1" for c in rx["success_by_scene"]], [c == "1" for c in ry["success_by_scene"]]
            paired = paired_sign_test(sx, sy)
            # how many points of difference the scenes rule out: "as good as" within this interval
            difference = paired_difference(sx, sy)["ci95"]
        return {"ratio": round(rx["success_rate"] / ry["success_rate"], 3) if ry["success_rate"] else None,
                "difference": round(rx["success_rate"] - ry["success_rate"], 3), "difference_ci95": difference,
                "intervals_separate": bool(separated), "paired_scenes": paired}

    def compare(x: str, y: str) -> dict | None:
        if x not in results or y not in results:
            return None
        rx, ry = results[x], results[y]
        out = contrast(rx, ry)
        # each held-out block is tested on its own, pooled neither with the training-time scenes nor
        # with another block: each replicates a comparison on scenes that no decision was based on
        out["heldout"] = [{"seeds": bx["seeds"], **contrast(bx, by)}
                          for bx, by in zip(rx["heldout"], ry["heldout"], strict=True)]
        return out

    # the project's own report command over the same runs: the paper-style table + a curves PNG
    from lerobot_precise_labels.training.report import ReportConfig, build_report, format_markdown

    runs = [work / "train" / results[name]["run"] for name in chosen]
    # against steps: every set trains for the same steps, on datasets of 10 to 60 demonstrations
    paper_table = build_report(ReportConfig(runs=runs, names=chosen, window=2, plot=work / "training_curves.png",
                                            plot_x="step"))
    (work / "report.md").write_text(format_markdown(paper_table))
    plot_scenes(results, work / "scenes.png")
    report = {
        "benchmark": "policy_lowdim", "task": t, "horizon_steps": spec.horizon_steps,
        "variant": "low-dim (observation.state + observation.environment_state), diffusion U-Net "
                   + "/".join(map(str, a.down_dims)),
        "td_episodes": n, "small_td_episodes": k, "mix_hd_episodes": plan.n_mix_hd, "hd_start_at_home_of": a.hd_start_at_home_of, "training_steps": a.steps, "eval_every": a.eval_every,
        "rollouts_per_evaluation": a.rollouts, "heldout_rollouts": list(a.heldout_sizes()), "best_rule": best,
        "sets": results,
        "comparisons": {"hd_best_over_td": compare("hd_best", "td"),
                        "hd_next_pose_1_over_td": compare("hd_next_pose_1", "td"),
                        "hd_best_vs_hd_next_pose_1": compare("hd_best", "hd_next_pose_1"),
                        "hd_best_oracle_over_td": compare("hd_best_oracle", "td"),
                        "td_small_hd_best_vs_td_small": compare("td_small_hd_best", "td_small"),
                        "td_small_hd_best_vs_td": compare("td_small_hd_best", "td")},
        "hd_label_accuracy": {key: accuracy.get(key) for key in LABEL_ACCURACY_KEYS},
        # the second HD block's (None: no second block)
        "hd_more_label_accuracy": {key: accuracy_more.get(key) for key in LABEL_ACCURACY_KEYS} if accuracy_more else None,
        "hd_blocks": list(plan.hd_blocks),
        "report_markdown": str(work / "report.md"), "curves_png": str(work / "training_curves.png"),
        "scenes_png": str(work / "scenes.png"),
        "seconds_per_stage": seconds, "workdir": str(work),
    }
    print(json.dumps(report, indent=1))
    (work / "policy_lowdim.json").write_text(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    main()
