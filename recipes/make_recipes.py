#!/usr/bin/env python
"""Write the `lerobot-train` recipes of the paper's table: ``python recipes/make_recipes.py``.

Why a generator: 5 tasks x 7 TD/HD mixes = 35 config files that differ only in the task, the
mix and the numbers derived from the dataset size (steps, evaluation and checkpoint periods).
Writing them by hand invites drift; this script is the single place that says what the
reference training setup is, and ``tests/test_recipes.py`` checks every file it wrote against
the same rules by parsing it with LeRobot's own ``TrainPipelineConfig`` (draccus).

Format: YAML. ``lerobot-train --config_path=FILE`` accepts ``.yaml`` (draccus picks the parser
from the extension; verified with lerobot 0.6.1), and YAML ``#`` comments are real comments, so
every file states in its header the exact generate/convert/label/mix commands that build its
dataset. (JSON would need a comment *field*, and draccus rejects unknown fields: "The fields
`_comment` are not valid for TrainPipelineConfig".)

Reference setup (the paper's): LeRobot's diffusion policy with its default U-Net
(``down_dims`` 512/1024/2048), inputs ``observation.images.agentview`` +
``observation.images.wrist`` (84x84 RGB) + ``observation.state`` (10-D tool pose + opening),
output the 10-D ``action``; 3000 epochs; evaluation on 50 initial conditions
(``eval.n_episodes=50``) in ``env.type=robosuite_precise`` with the Panda, every 50 epochs.

Steps from epochs. LeRobot counts an epoch as ``num_frames`` samples (its training log prints
``epch = step * batch_size / num_frames``), so::

    eval_freq_steps = ceil(EVAL_EVERY_EPOCHS * frames / batch_size)
    steps           = (EPOCHS / EVAL_EVERY_EPOCHS) * eval_freq_steps      (>= 3000 epochs)
    save_freq       = (SAVE_EVERY_EPOCHS / EVAL_EVERY_EPOCHS) * eval_freq_steps

``frames`` is the mix's frame count. Before the datasets exist it is estimated as
``(td_episodes + hd_episodes) * mean frames per episode`` (``FRAMES_PER_EPISODE`` below, with
where each number comes from); once a mix exists, ``--use_datasets=true`` reads its exact
``total_frames`` from ``<data_root>/mix/<name>/meta/info.json`` and rewrites the file. Each file
says in its header which of the two it used.

Every task's evaluation horizon (``env.episode_length``) is read from the task registry
(``lerobot_precise_labels.sim.tasks``), not copied here.

Usage::

    python recipes/make_recipes.py                          # estimates; writes recipes/<task>/<mix>.yaml
    python recipes/make_recipes.py --use_datasets=true      # exact frame counts where data/mix/<name> exists
    python recipes/make_recipes.py --check=true             # exit 1 if a file on disk differs (CI)

It also rewrites the table between the markers in ``recipes/README.md``.

The smoke recipes (``recipes/smoke/*.yaml``) are written too; they are fixed (no dataset-size
arithmetic) and small enough for a CPU.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from lerobot_precise_labels.sim.object_state import environment_state_dim
from lerobot_precise_labels.sim.tasks import available_tasks, get_task
from lerobot_precise_labels.training import NORMALIZATION_MAPPING

RECIPES_DIR = Path(__file__).resolve().parent

# --- the reference training setup -------------------------------------------------------------
EPOCHS = 3000
EVAL_EVERY_EPOCHS = 50  # 60 evaluations per run: enough for "mean of the best 10 consecutive"
SAVE_EVERY_EPOCHS = 500  # 6 checkpoints; a reference checkpoint (weights + Adam state) is ~3 GB
EVAL_EPISODES = 50
BATCH_SIZE = 64  # Diffusion Policy's robomimic image setting
NUM_WORKERS = 8
TD_SOURCE_EPISODES = 200  # most TD any mix of the table takes (200TD+0HD)
HD_SOURCE_EPISODES = 400  # most HD any mix takes (50TD+400HD)
TD_SEED, HD_SEED, MIX_SEED = 0, 1, 0  # distinct scene seeds for the TD and HD sources

# (td_episodes, hd_episodes) of the paper's table, in its column order
MIXES: tuple[tuple[int, int], ...] = ((50, 0), (200, 0), (0, 200), (50, 50), (50, 100), (50, 200), (50, 400))


@dataclass(frozen=True)
class TaskRecipe:
    name: str  # the paper's task id, used in every path and passed as --task / env.task
    frames_per_episode: int  # mean demo length at 20 Hz, for the step estimate
    frames_source: str  # where frames_per_episode comes from

    @property
    def episode_length(self) -> int:
        """Evaluation rollout limit (env.episode_length, 20 Hz steps): the task's own horizon."""
        return get_task(self.name).horizon_steps


# the paper's tasks, in its table's column order, as their modules declare them (FACTS)
TASKS: tuple[TaskRecipe, ...] = tuple(TaskRecipe(get_task(t).paper_name, get_task(t).frames_per_episode,
                                                 get_task(t).frames_source)
                                      for t in sorted((t for t in available_tasks() if get_task(t).paper_name),
                                                      key=lambda t: get_task(t).paper_column))

IMAGE_INPUTS = {
    "observation.images.agentview": {"type": "VISUAL", "shape": [3, 84, 84]},
    "observation.images.wrist": {"type": "VISUAL", "shape": [3, 84, 84]},
    "observation.state": {"type": "STATE", "shape": [10]},
}
ACTION_OUTPUT = {"action": {"type": "ACTION", "shape": [10]}}
CLI = "lerobot-precise-labels"


def mix_name(task: str, td: int, hd: int) -> str:
    return f"{task}_{td}td_{hd}hd"


def schedule(frames: int, batch_size: int = BATCH_SIZE) -> dict[str, int]:
    """steps / env_eval_freq / save_freq for EPOCHS epochs of ``frames`` frames (see module doc)."""
    eval_freq = math.ceil(EVAL_EVERY_EPOCHS * frames / batch_size)
    return {
        "steps": (EPOCHS // EVAL_EVERY_EPOCHS) * eval_freq,
        "env_eval_freq": eval_freq,
        "save_freq": (SAVE_EVERY_EPOCHS // EVAL_EVERY_EPOCHS) * eval_freq,
    }


def dataset_commands(task: str, td: int, hd: int) -> list[str]:
    """The exact commands that build data/mix/<task>_<td>td_<hd>hd (sources shared per task)."""
    cmds = []
    if td:
        cmds += [
            f"{CLI} generate --task={task} --robot=panda --episodes={TD_SOURCE_EPISODES} --seed={TD_SEED} "
            f"--output=data/{task}_panda.hdf5 --workers=2",
            f"{CLI} convert --input=data/{task}_panda.hdf5 --output_root=data/{task}_td "
            f"--repo_id=local/{task}_td --role=td --reconstruction_views=false --workers=2",
        ]
    if hd:
        cmds += [
            f"{CLI} generate --task={task} --robot=iiwa --episodes={HD_SOURCE_EPISODES} --seed={HD_SEED} "
            f"--output=data/{task}_iiwa.hdf5 --workers=2",
            f"{CLI} convert --input=data/{task}_iiwa.hdf5 --output_root=data/{task}_hd "
            f"--repo_id=local/{task}_hd --role=hd --workers=2",
            f"{CLI} label --input_root=data/{task}_hd --output_root=data/{task}_hd_labelled --workers=2",
        ]
    name = mix_name(task, td, hd)
    cmds.append(
        f"{CLI} mix --td_root=data/{task}_td --td_episodes={td} --hd_root=data/{task}_hd_labelled "
        f"--hd_episodes={hd} --seed={MIX_SEED} --output_root=data/mix/{name} --repo_id=local/{name}"
    )
    return cmds


def dataset_frames(data_root: Path, name: str) -> int | None:
    info = data_root / "mix" / name / "meta" / "info.json"
    return int(json.loads(info.read_text())["total_frames"]) if info.exists() else None


def reference_config(t: TaskRecipe, td: int, hd: int, frames: int) -> dict:
    name = mix_name(t.name, td, hd)
    return {
        "dataset": {"repo_id": f"local/{name}", "root": f"data/mix/{name}"},
        "env": {"type": "robosuite_precise", "task": t.name, "robot": "panda", "fps": 20,
                "episode_length": t.episode_length, "obs_type": "pixels_agent_pos", "image_size_px": 84},
        "policy": {
            "type": "diffusion",
            "device": "cuda",
            "push_to_hub": False,
            "input_features": IMAGE_INPUTS,
            "output_features": ACTION_OUTPUT,
            "normalization_mapping": dict(NORMALIZATION_MAPPING),
            # Diffusion Policy's robomimic settings: 2 observations, predict 16, execute 8
            "n_obs_steps": 2,
            "horizon": 16,
            "n_action_steps": 8,
            "drop_n_last_frames": 7,  # horizon - n_action_steps - n_obs_steps + 1
            "vision_backbone": "resnet18",
            # trained from scratch with GroupNorm (as Diffusion Policy does for robomimic); also
            # means no torchvision download on an offline GPU machine
            "pretrained_backbone_weights": None,
            "use_group_norm": True,
            "crop_shape": [76, 76],
            "crop_is_random": True,
            "use_separate_rgb_encoder_per_camera": True,
            "down_dims": [512, 1024, 2048],  # LeRobot's default U-Net
        },
        "output_dir": f"outputs/train/{name}",
        "job_name": name,
        "seed": 1000,
        "batch_size": BATCH_SIZE,
        "num_workers": NUM_WORKERS,
        **schedule(frames),
        "log_freq": 200,
        "save_checkpoint": True,
        "eval": {"n_episodes": EVAL_EPISODES, "batch_size": 10, "use_async_envs": True},
        "wandb": {"enable": False},
    }


def _smoke_config(lowdim: bool) -> dict:
    inputs = ({"observation.environment_state": {"type": "ENV", "shape": [environment_state_dim("lift")]},
               "observation.state": {"type": "STATE", "shape": [10]}} if lowdim else IMAGE_INPUTS)
    name = "lift_smoke_lowdim" if lowdim else "lift_smoke"
    return {
        "dataset": {"repo_id": "local/lift_2td_2hd", "root": "data/mix/lift_2td_2hd"},
        "env": {"type": "robosuite_precise", "task": "lift", "robot": "panda", "fps": 20, "episode_length": 10,
                "obs_type": "environment_state_agent_pos" if lowdim else "pixels_agent_pos", "image_size_px": 84},
        "policy": {
            "type": "diffusion",
            "device": "cpu",
            "push_to_hub": False,
            "input_features": inputs,
            "output_features": ACTION_OUTPUT,
            "normalization_mapping": dict(NORMALIZATION_MAPPING),
            "n_obs_steps": 2,
            "horizon": 8,  # a multiple of 2**len(down_dims) = 4
            "n_action_steps": 4,
            "drop_n_last_frames": 3,
            "pretrained_backbone_weights": None,
            "use_group_norm": True,
            "down_dims": [32, 64],
            "diffusion_step_embed_dim": 32,
            "spatial_softmax_num_keypoints": 8,
            "num_inference_steps": 5,
        },
        "output_dir": f"outputs/smoke/{name}",
        "job_name": name,
        "seed": 1000,
        "batch_size": 2,
        "num_workers": 0,
        "steps": 4,
        "env_eval_freq": 4,
        "save_freq": 4,
        "log_freq": 1,
        "save_checkpoint": True,
        "eval": {"n_episodes": 1, "batch_size": 1, "use_async_envs": False},
        "wandb": {"enable": False},
    }


SMOKE_DATA_COMMANDS = [
    f"{CLI} generate --task=lift --robot=panda --episodes=2 --seed=0 --output=data/lift_panda.hdf5",
    f"{CLI} generate --task=lift --robot=iiwa --episodes=2 --seed=1 --output=data/lift_iiwa.hdf5",
    f"{CLI} convert --input=data/lift_panda.hdf5 --output_root=data/lift_td --repo_id=local/lift_td --role=td --reconstruction_views=false",
    f"{CLI} convert --input=data/lift_iiwa.hdf5 --output_root=data/lift_hd --repo_id=local/lift_hd --role=hd",
    f"{CLI} label --input_root=data/lift_hd --output_root=data/lift_hd_labelled",
    f"{CLI} mix --td_root=data/lift_td --td_episodes=2 --hd_root=data/lift_hd_labelled --hd_episodes=2 "
    "--seed=0 --output_root=data/mix/lift_2td_2hd --repo_id=local/lift_2td_2hd",
]


# --- YAML writing -------------------------------------------------------------------------------
class _RecipeDumper(yaml.SafeDumper):
    """PyYAML's safe dumper with lists in flow style (``shape: [3, 84, 84]``), mappings as blocks."""


_RecipeDumper.add_representer(
    list, lambda dumper, value: dumper.represent_sequence("tag:yaml.org,2002:seq", value, flow_style=True))


def _yaml(cfg: dict) -> str:
    return yaml.dump(cfg, Dumper=_RecipeDumper, sort_keys=False, default_flow_style=False, width=120)


def _comment(text: str) -> list[str]:
    return [("# " + line).rstrip() for line in text.splitlines()]


def render(header: str, cfg: dict) -> str:
    return "\n".join(_comment(header)) + "\n" + _yaml(cfg)


def reference_file(t: TaskRecipe, td: int, hd: int, data_root: Path | None) -> tuple[str, str]:
    name = mix_name(t.name, td, hd)
    exact = dataset_frames(data_root, name) if data_root is not None else None
    frames = exact if exact is not None else (td + hd) * t.frames_per_episode
    s = schedule(frames)
    if exact is not None:
        frames_line = f"frames = {frames} (exact: total_frames of data/mix/{name}/meta/info.json)"
    else:
        frames_line = (f"frames = {frames} ESTIMATED = ({td} TD + {hd} HD episodes) x {t.frames_per_episode} "
                       f"frames/episode\n  ({t.frames_source}); after the mix exists, rerun "
                       "`python recipes/make_recipes.py --use_datasets=true` for the exact count")
    header = "\n".join([
        f"lerobot-train recipe: {t.name}, {td} TD + {hd} HD. GENERATED by recipes/make_recipes.py: edit that, not this.",
        "",
        "Run (from the repository root; the installed plugin lerobot_env_precise_labels registers the env):",
        f"  mkdir -p outputs/train && lerobot-train --config_path=recipes/{t.name}/{td}td_{hd}hd.yaml \\",
        "      2>&1 | tee outputs/train/" + name + ".log",
        "  (lerobot-train does not write its evaluations to disk; `lerobot-precise-labels report` reads them from",
        "   that log. Overrides go after --config_path, e.g. --policy.device=cpu --output_dir=... .)",
        "",
        f"Dataset data/mix/{name}: build it with (TD/HD sources are shared by all {t.name} recipes)",
        *(f"  {c}" for c in dataset_commands(t.name, td, hd)),
        "",
        f"Schedule: {EPOCHS} epochs, evaluation ({EVAL_EPISODES} episodes) every {EVAL_EVERY_EPOCHS} epochs, "
        f"checkpoint every {SAVE_EVERY_EPOCHS}.",
        "  One epoch = frames samples (LeRobot's own count), batch_size = " + str(BATCH_SIZE) + ":",
        f"  {frames_line}",
        f"  env_eval_freq = ceil({EVAL_EVERY_EPOCHS} * frames / {BATCH_SIZE}) = {s['env_eval_freq']}; "
        f"steps = {EPOCHS // EVAL_EVERY_EPOCHS} * env_eval_freq = {s['steps']}; "
        f"save_freq = {SAVE_EVERY_EPOCHS // EVAL_EVERY_EPOCHS} * env_eval_freq = {s['save_freq']}",
    ])
    return f"{t.name}/{td}td_{hd}hd.yaml", render(header, reference_config(t, td, hd, frames))


def smoke_file(lowdim: bool) -> tuple[str, str]:
    name = "lift_smoke_lowdim" if lowdim else "lift_smoke"
    what = ("low-dim: observation.environment_state (lift cube pose, 7-D) + observation.state, no images"
            if lowdim else "images: agentview + wrist 84x84 + observation.state")
    header = "\n".join([
        f"CPU smoke recipe ({what}). GENERATED by recipes/make_recipes.py.",
        "4 training steps with a tiny U-Net, then one 10-step evaluation episode and a checkpoint",
        "(outputs/smoke/" + name + "/checkpoints/000004/). No download: backbone from scratch, GroupNorm.",
        "Run:",
        f"  lerobot-train --config_path=recipes/smoke/{name}.yaml",
        "  (the output_dir must not exist: rm -rf outputs/smoke/" + name + " or pass --output_dir=...)",
        "Dataset data/mix/lift_2td_2hd (a few minutes on 2 cores):",
        *(f"  {c}" for c in SMOKE_DATA_COMMANDS),
    ])
    return f"smoke/{name}.yaml", render(header, _smoke_config(lowdim))


TABLE_START, TABLE_END = "<!-- recipes-table:start (make_recipes.py) -->", "<!-- recipes-table:end -->"


def readme_table(data_root: Path | None = None) -> str:
    """The recipes table of recipes/README.md: task x mix, each cell the file and its step count."""
    head = "| Task | frames/episode | " + " | ".join(f"{td} TD + {hd} HD" for td, hd in MIXES) + " |"
    lines = [head, "|---|---:|" + "---|" * len(MIXES)]
    for t in TASKS:
        cells = []
        for td, hd in MIXES:
            name = mix_name(t.name, td, hd)
            exact = dataset_frames(data_root, name) if data_root is not None else None
            steps = schedule(exact if exact is not None else (td + hd) * t.frames_per_episode)["steps"]
            cells.append(f"[`{td}td_{hd}hd`]({t.name}/{td}td_{hd}hd.yaml) {steps / 1e6:.2f}M")
        lines.append(f"| {t.name} | {t.frames_per_episode} | " + " | ".join(cells) + " |")
    return "\n".join([TABLE_START, *lines, TABLE_END])


def _with_table(readme: str, table: str) -> str:
    if TABLE_START not in readme or TABLE_END not in readme:
        raise ValueError(f"recipes/README.md lacks the markers {TABLE_START} ... {TABLE_END}")
    head, rest = readme.split(TABLE_START, 1)
    return head + table + rest.split(TABLE_END, 1)[1]


def all_files(data_root: Path | None = None) -> dict[str, str]:
    """Relative path under recipes/ -> file text, for every recipe this script owns."""
    files = dict(reference_file(t, td, hd, data_root) for t in TASKS for td, hd in MIXES)
    files.update(smoke_file(lowdim) for lowdim in (False, True))
    return files


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--use_datasets", type=lambda s: s.lower() in ("1", "true", "yes"), default=False,
                   help="read exact frame counts from <data_root>/mix/<name>/meta/info.json where present")
    p.add_argument("--data_root", type=Path, default=Path("data"))
    p.add_argument("--check", type=lambda s: s.lower() in ("1", "true", "yes"), default=False,
                   help="write nothing; exit 1 if any file on disk differs from what would be written")
    p.add_argument("--out", type=Path, default=RECIPES_DIR)
    a = p.parse_args(argv)
    files = all_files(a.data_root if a.use_datasets else None)
    stale = []
    for rel, text in files.items():
        path = a.out / rel
        if a.check:
            if not path.exists() or path.read_text() != text:
                stale.append(rel)
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    readme = a.out / "README.md"
    if readme.exists():
        text = _with_table(readme.read_text(), readme_table(a.data_root if a.use_datasets else None))
        if a.check:
            if readme.read_text() != text:
                stale.append("README.md (recipes table)")
        else:
            readme.write_text(text)
    if a.check:
        if stale:
            print("stale or missing recipes (run python recipes/make_recipes.py):\n  " + "\n  ".join(stale))
            return 1
        print(f"{len(files)} recipes up to date")
        return 0
    print(f"wrote {len(files)} recipes under {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
