"""The paper's policies see images: a short TD-alone and HD-alone image diffusion policy of one
task, trained and evaluated on a CUDA machine, sized to finish in about 10 minutes there.

    uv run python benchmarks/image_policy.py                          # square_d0, 10 TD / 10 HD, cuda
    uv run python benchmarks/image_policy.py --device=cpu --steps=4 --demos=2 --rollouts=1 --episode_length=10
                                                                      # the chain on a CPU (a check, not a result)

Stages (each skipped when its output exists, so a killed run resumes): Panda TD and iiwa HD
demonstrations (``generate``, the HD ones starting at the Panda's home pose), conversion with
the policy views (and, for HD, the reconstruction views), ``label`` with the default rule,
``mix --images=true`` into a TD-only and an HD-only set, ``lerobot-train`` on the task's image
recipe (``recipes/<task>/50td_0hd.yaml``: its network, overridden only in steps, batch, device
and schedule), and ``lerobot-eval`` on ``--rollouts`` Panda scenes from seed 1000 (the same
scenes for both sets).

Prints JSON: per set the training steps, seconds and steps/s, the median update and data
seconds per step from the training log, the evaluation's successes with a Wilson 95% interval,
and each stage's seconds. A result needs its device named: run it where a GPU is lent and
report the JSON with the machine; the low-dim table (paper_table.py) stays the result until then.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from flags import parse
from intervals import wilson
from policy_lowdim import _bin, canonical_task, parse_log, run_logged

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


@dataclass
class ImagePolicyConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    task: str = "square_d0"
    demos: int = 10  # per set: TD demonstrations for the TD set, HD for the HD set
    steps: int = 2000
    batch_size: int = 64
    device: str = "cuda"
    workers: int = 8  # generate / convert / label processes, and the data loader's workers
    rollouts: int = 10  # Panda scenes per set, seeds 1000 ...
    eval_batch: int = 10
    episode_length: int = 0  # 0: the task's own horizon
    workdir: Path = Path("runs/image_policy")

    def __post_init__(self):
        for name in ("demos", "steps", "batch_size", "workers", "rollouts", "eval_batch"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name} must be >= 1, got {getattr(self, name)}")
        if self.device not in ("cuda", "cpu", "mps"):
            raise ValueError(f"--device must be cuda, cpu or mps, got {self.device!r}")


def main() -> None:
    a = parse(ImagePolicyConfig)
    task = canonical_task(a.task)
    # recipes are named by the paper's task names (square_d0), the simulator's tasks by ours (square)
    names = [n for n in (a.task, task, f"{task}_d0") if (RECIPES / n / "50td_0hd.yaml").exists()]
    recipe = RECIPES / (names[0] if names else task) / "50td_0hd.yaml"
    if not recipe.exists():
        raise SystemExit(f"{recipe}: no image recipe for {task} (recipes/make_recipes.py writes one per task)")
    if a.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise SystemExit("--device=cuda: no CUDA device here; run it on a GPU machine, or --device=cpu for a check")
    work = a.workdir / task
    work.mkdir(parents=True, exist_ok=True)
    log = work / "commands.log"
    cli = [_bin("lerobot-precise-labels")]
    seconds: dict[str, float] = {}

    def once(name: str, target: Path, cmd: list[str]) -> None:
        if not target.exists():
            seconds[name] = round(run_logged(cmd, log), 1)

    w = str(a.workers)
    once("generate_td", work / "td.hdf5", cli + ["generate", f"--task={task}", "--robot=panda", f"--episodes={a.demos}",
                                               "--seed=100", f"--output={work / 'td.hdf5'}", f"--workers={w}"])
    once("generate_hd", work / "hd.hdf5", cli + ["generate", f"--task={task}", "--robot=iiwa", f"--episodes={a.demos}",
                                               "--seed=200", f"--output={work / 'hd.hdf5'}", f"--workers={w}",
                                               "--start_at_home_of=panda"])
    once("convert_td", work / "td", cli + ["convert", f"--input={work / 'td.hdf5'}", f"--output_root={work / 'td'}",
                                          f"--repo_id=local/{task}_td", "--role=td", "--reconstruction_views=false",
                                          f"--workers={w}"])
    once("convert_hd", work / "hd", cli + ["convert", f"--input={work / 'hd.hdf5'}", f"--output_root={work / 'hd'}",
                                          f"--repo_id=local/{task}_hd", "--role=hd", f"--workers={w}"])
    once("label_hd", work / "hd_labelled", cli + ["label", f"--input_root={work / 'hd'}",
                                                 f"--output_root={work / 'hd_labelled'}", f"--workers={w}"])
    sets = {"td": (work / "td", a.demos, 0), "hd": (work / "hd_labelled", 0, a.demos)}
    results = {}
    for name, (source, n_td, n_hd) in sets.items():
        mixed = work / "mix" / name
        flags = ([f"--td_root={source}", f"--td_episodes={n_td}", f"--hd_episodes={n_hd}"] if n_td
                 else [f"--hd_root={source}", f"--hd_episodes={n_hd}", f"--td_episodes={n_td}"])
        once(f"mix_{name}", mixed, cli + ["mix", *flags, "--seed=0", f"--output_root={mixed}",
                                         f"--repo_id=local/{task}_{name}", "--images=true"])
        out = work / "train" / name
        train_log = work / "train" / f"{name}.log"
        if not (out / "checkpoints" / "last" / "pretrained_model").exists():
            shutil.rmtree(out, ignore_errors=True)
            train_log.unlink(missing_ok=True)
            cmd = [_bin("lerobot-train"), f"--config_path={recipe}", f"--dataset.root={mixed}",
                   f"--dataset.repo_id=local/{task}_{name}", f"--output_dir={out}", f"--job_name={task}_{name}",
                   f"--steps={a.steps}", f"--save_freq={a.steps}", f"--env_eval_freq={10 * a.steps}",
                   f"--batch_size={a.batch_size}", f"--num_workers={a.workers}", f"--policy.device={a.device}",
                   f"--log_freq={max(1, min(200, a.steps // 10))}", "--wandb.enable=false"]
            t0 = time.perf_counter()
            run_logged(cmd, train_log)
            seconds[f"train_{name}"] = round(time.perf_counter() - t0, 1)
        dest = work / "eval" / name
        if not (dest / "eval_info.json").exists():
            shutil.rmtree(dest, ignore_errors=True)
            env = ["--env.type=robosuite_precise", f"--env.task={task}", "--env.robot=panda",
                   "--env.obs_type=pixels_agent_pos"]
            if a.episode_length:
                env.append(f"--env.episode_length={a.episode_length}")
            seconds[f"eval_{name}"] = round(run_logged(
                [_bin("lerobot-eval"), f"--policy.path={out / 'checkpoints' / 'last' / 'pretrained_model'}", *env,
                 f"--eval.n_episodes={a.rollouts}", f"--eval.batch_size={min(a.eval_batch, a.rollouts)}",
                 "--eval.use_async_envs=false", f"--policy.device={a.device}", "--seed=1000", f"--output_dir={dest}"],
                work / "eval" / f"{name}.log"), 1)
        info = json.loads((dest / "eval_info.json").read_text())
        k = sum(bool(s) for t in info.get("per_task", []) for s in t["metrics"]["successes"])
        timing = parse_log(train_log)
        train_s = seconds.get(f"train_{name}")
        results[name] = {"td_episodes": n_td, "hd_episodes": n_hd, "steps": a.steps, "train_s": train_s,
                         "steps_per_s": round(a.steps / train_s, 2) if train_s else None,
                         "update_s_per_step": timing["update_s_per_step"], "data_s_per_step": timing["data_s_per_step"],
                         "successes": k, "rollouts": a.rollouts,
                         "wilson95": [round(x, 4) for x in wilson(k, a.rollouts)]}
    device = a.device
    if a.device == "cuda":
        import torch

        device = torch.cuda.get_device_name(0)
    print(json.dumps({"benchmark": "image_policy", "task": task, "device": device, "recipe": str(recipe.name),
                      "demos": a.demos, "steps": a.steps, "batch_size": a.batch_size,
                      "first_seed": 1000, "sets": results, "seconds_per_stage": seconds}, indent=1))


if __name__ == "__main__":
    main()
