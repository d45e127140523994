"""Every recipe under recipes/ parses with LeRobot's own ``TrainPipelineConfig`` (draccus, the
same call ``lerobot-train --config_path=FILE`` makes) and holds the values the paper's table
depends on. Nothing is skipped: no dataset or env is built, but a malformed file fails here
(the ``robosuite_precise`` env config rejects an unknown task at parse time, as ``lerobot-train``
would).
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import sys
import tempfile
from pathlib import Path

import draccus
import lerobot.policies  # noqa: F401  (registers the "diffusion" policy config, as lerobot-train does)
import pytest
import yaml
from lerobot.configs.train import TrainPipelineConfig

import lerobot_precise_labels.envs  # noqa: F401  (registers env type robosuite_precise)
from lerobot_precise_labels.sim.tasks import get_task

ROOT = Path(__file__).resolve().parents[1]
RECIPES = ROOT / "recipes"
_spec = importlib.util.spec_from_file_location("make_recipes", RECIPES / "make_recipes.py")
make_recipes = importlib.util.module_from_spec(_spec)
sys.modules["make_recipes"] = make_recipes
_spec.loader.exec_module(make_recipes)

REFERENCE = [(t, td, hd) for t in make_recipes.TASKS for td, hd in make_recipes.MIXES]
SMOKE = ["lift_smoke", "lift_smoke_lowdim"]


def _parse(path: Path) -> TrainPipelineConfig:
    """``TrainPipelineConfig.from_pretrained(FILE)``: what ``lerobot-train --config_path=FILE`` runs."""
    return TrainPipelineConfig.from_pretrained(str(path), cli_args=[])


def test_files_on_disk_are_what_the_generator_writes():
    """recipes/ is commit-ready output of make_recipes.py: no hand edits, nothing missing or extra."""
    expected = make_recipes.all_files()
    # files regenerated with --use_datasets=true (exact frame counts of data/mix/*) are fine too
    exact = make_recipes.all_files(ROOT / "data") if (ROOT / "data" / "mix").is_dir() else expected
    on_disk = {str(p.relative_to(RECIPES)) for p in RECIPES.rglob("*.yaml")}
    assert on_disk == set(expected), f"extra or missing recipe files: {sorted(on_disk ^ set(expected))}"
    stale = [rel for rel, text in expected.items() if (RECIPES / rel).read_text() not in (text, exact[rel])]
    assert not stale, f"run `python recipes/make_recipes.py`; stale: {stale}"
    assert len(expected) == 5 * 7 + 2


def test_schedule_is_3000_epochs():
    for frames in (1, 63, 64, 82_500, 1_000_003):
        s = make_recipes.schedule(frames, 64)
        assert s["env_eval_freq"] == math.ceil(50 * frames / 64)
        assert s["steps"] == 60 * s["env_eval_freq"]
        epochs = s["steps"] * 64 / frames
        assert 3000 <= epochs < 3000 + 60 * 64 / frames + 1e-9
        assert s["save_freq"] == 10 * s["env_eval_freq"] and s["steps"] % s["save_freq"] == 0


@pytest.mark.parametrize("task,td,hd", REFERENCE, ids=[f"{t.name}/{td}td_{hd}hd" for t, td, hd in REFERENCE])
def test_reference_recipe(task, td, hd):
    path = RECIPES / task.name / f"{td}td_{hd}hd.yaml"
    name = f"{task.name}_{td}td_{hd}hd"
    text = path.read_text()
    raw = yaml.safe_load(text)
    cfg = _parse(path)
    env = cfg.env
    assert type(env).__name__ == "RobosuitePreciseEnvConfig"
    assert (env.type, env.task, env.robot, env.obs_type, env.image_size_px, env.fps) == (
        "robosuite_precise", task.name, "panda", "pixels_agent_pos", 84, 20)
    assert env.episode_length == task.episode_length == get_task(task.name).horizon_steps
    assert raw["env"]["episode_length"] == env.episode_length

    # dataset = the mix the mix command writes
    assert cfg.dataset.repo_id == f"local/{name}"
    assert cfg.dataset.root == f"data/mix/{name}"
    mix_cmd = [line for line in text.splitlines() if "lerobot-precise-labels mix " in line]
    assert len(mix_cmd) == 1
    assert (f"--td_episodes={td} " in mix_cmd[0] and f"--hd_episodes={hd} " in mix_cmd[0]
            and f"--output_root=data/mix/{name} " in mix_cmd[0] and mix_cmd[0].endswith(f"--repo_id=local/{name}"))
    for cmd in make_recipes.dataset_commands(task.name, td, hd):
        assert cmd in text
    assert ("generate --task=" + task.name + " --robot=panda" in text) == (td > 0)
    assert ("generate --task=" + task.name + " --robot=iiwa" in text) == (hd > 0)
    assert ("lerobot-precise-labels label " in text) == (hd > 0)

    # policy: diffusion, default U-Net, agentview + wrist 84x84 + tool pose, no download, no push
    p = cfg.policy
    assert p.type == "diffusion"
    assert tuple(p.down_dims) == (512, 1024, 2048)
    assert p.horizon % 2 ** len(p.down_dims) == 0
    assert {k: (ft.type.value, tuple(ft.shape)) for k, ft in p.input_features.items()} == {
        "observation.images.agentview": ("VISUAL", (3, 84, 84)),
        "observation.images.wrist": ("VISUAL", (3, 84, 84)),
        "observation.state": ("STATE", (10,)),
    }
    assert {k: (ft.type.value, tuple(ft.shape)) for k, ft in p.output_features.items()} == {"action": ("ACTION", (10,))}
    assert p.pretrained_backbone_weights is None and p.use_group_norm
    assert p.push_to_hub is False
    assert raw["policy"]["device"] == "cuda"  # (parsing on a CPU machine switches it to cpu, with a warning)
    p.validate_features()

    # schedule: 3000 epochs of the (estimated) mix, evaluation on 50 initial conditions
    m = re.search(r"^#   frames = (\d+) (ESTIMATED|\(exact)", text, re.M)
    assert m, "the header must say how frames was obtained"
    frames = int(m[1])
    if m[2] == "ESTIMATED":
        assert frames == (td + hd) * task.frames_per_episode
    else:  # written with --use_datasets=true: the mix's own count
        info = json.loads((ROOT / "data" / "mix" / name / "meta" / "info.json").read_text())
        assert frames == info["total_frames"]
    s = make_recipes.schedule(frames, cfg.batch_size)
    assert (cfg.steps, cfg.env_eval_freq, cfg.save_freq) == (s["steps"], s["env_eval_freq"], s["save_freq"])
    assert 3000 <= cfg.steps * cfg.batch_size / frames < 3001
    assert cfg.eval.n_episodes == 50
    assert cfg.save_checkpoint and not cfg.wandb.enable
    assert cfg.output_dir == Path(f"outputs/train/{name}") and cfg.job_name == name

    # lerobot-train's own validation (presets, hub checks) passes for a fresh output dir
    cfg.output_dir = Path(tempfile.mkdtemp()) / "run"
    cfg.validate()


@pytest.mark.parametrize("name", SMOKE)
def test_smoke_recipe(name):
    cfg = _parse(RECIPES / "smoke" / f"{name}.yaml")
    p = cfg.policy
    assert p.type == "diffusion" and p.device == "cpu" and p.push_to_hub is False
    assert tuple(p.down_dims) == (32, 64) and p.horizon == 8 and p.horizon % 2 ** len(p.down_dims) == 0
    assert p.pretrained_backbone_weights is None and p.use_group_norm
    assert p.drop_n_last_frames == p.horizon - p.n_action_steps - p.n_obs_steps + 1
    assert cfg.steps <= 10 and cfg.batch_size <= 4 and cfg.num_workers == 0
    assert 0 < cfg.env_eval_freq <= cfg.steps and cfg.eval.n_episodes == 1 and cfg.env.episode_length <= 20
    assert cfg.save_checkpoint and not cfg.wandb.enable
    assert (cfg.env.type, cfg.env.task) == ("robosuite_precise", "lift")
    inputs = {k: ft.type.value for k, ft in p.input_features.items()}
    if name.endswith("lowdim"):
        assert cfg.env.obs_type == "environment_state_agent_pos"
        assert inputs == {"observation.environment_state": "ENV", "observation.state": "STATE"}
        # the env's environment_state is what the policy expects (7 per lift object)
        assert tuple(p.input_features["observation.environment_state"].shape) == cfg.env.features["environment_state"].shape
    else:
        assert cfg.env.obs_type == "pixels_agent_pos"
        assert inputs == {"observation.images.agentview": "VISUAL", "observation.images.wrist": "VISUAL",
                          "observation.state": "STATE"}
    p.validate_features()
    cfg.output_dir = Path(tempfile.mkdtemp()) / "run"
    cfg.validate()


def test_readme_lists_every_recipe():
    readme = (RECIPES / "README.md").read_text()
    tables = {make_recipes.readme_table()}
    if (ROOT / "data" / "mix").is_dir():
        tables.add(make_recipes.readme_table(ROOT / "data"))
    assert any(t in readme for t in tables), "recipes table stale: run python recipes/make_recipes.py"
    for t, td, hd in REFERENCE:
        assert f"recipes/{t.name}/{td}td_{hd}hd.yaml" in readme or f"{t.name}/{td}td_{hd}hd.yaml" in readme
    for t in make_recipes.TASKS:
        assert f"| {t.name} | {t.frames_per_episode} |" in readme
    assert "lerobot_env_precise_labels" in readme  # how lerobot-train finds the env, with no flag


def test_the_env_plugin_is_installed_under_a_name_lerobot_imports():
    """LeRobot imports each installed distribution whose name starts with lerobot_env_, by that
    name: the plugin's distribution name and its module must be the same string."""
    import importlib
    import importlib.metadata
    import inspect

    from lerobot.utils import import_utils

    assert '"lerobot_env_"' in inspect.getsource(import_utils.register_third_party_plugins)
    names = [d.metadata["Name"] for d in importlib.metadata.distributions()]
    assert "lerobot_env_precise_labels" in names
    importlib.import_module("lerobot_env_precise_labels")
    from lerobot.envs.configs import EnvConfig

    assert "robosuite_precise" in EnvConfig.get_known_choices()


def test_json_is_not_needed_but_would_be_rejected_with_comment_fields():
    """Why the recipes are YAML: a comment *field* in JSON is an unknown field to draccus."""
    raw = yaml.safe_load((RECIPES / "smoke" / "lift_smoke.yaml").read_text())
    raw["_comment"] = "commands ..."
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(raw, f)
    with pytest.raises(draccus.utils.DecodingError, match="_comment"):
        TrainPipelineConfig.from_pretrained(f.name, cli_args=[])
