"""The real LeRobot loop on our data and env: `lerobot-train` with the smoke recipes (a few
steps, evaluation on the `robosuite_precise` env, a checkpoint), then `lerobot-eval` on it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_precise_labels.mixing.mix import MixConfig, mix

REPO = Path(__file__).resolve().parents[1]


def _bin(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{' '.join(cmd)}\n--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n{proc.stderr[-3000:]}"
    return proc


@pytest.mark.e2e
@pytest.mark.parametrize("recipe, images", [("lift_smoke.yaml", True), ("lift_smoke_lowdim.yaml", False)])
def test_smoke_recipe_trains_evaluates_and_checkpoints(lift_td_hd, tmp_path, recipe, images):
    """lerobot-train and lerobot-eval as a user runs them: no --env.discover_packages_path, the env
    found through the installed plugin lerobot_env_precise_labels (plugins/)."""
    data = tmp_path / "mix"
    mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=2, hd_root=lift_td_hd["hd_labelled"], hd_episodes=2,
                  output_root=data, repo_id="local/lift_2td_2hd", images=images), show_progress=False)
    out = tmp_path / "train"
    proc = _run([_bin("lerobot-train"), f"--config_path={REPO / 'recipes' / 'smoke' / recipe}",
                 f"--dataset.root={data}", f"--output_dir={out}"], cwd=tmp_path)
    log = proc.stdout + proc.stderr
    assert "Eval policy at step 4" in log and "pc_success" in log  # evaluation ran on our env during training
    model_dir = out / "checkpoints" / "000004" / "pretrained_model"
    assert (model_dir / "model.safetensors").stat().st_size > 10_000
    saved = json.loads((model_dir / "train_config.json").read_text())
    assert saved["env"]["type"] == "robosuite_precise" and saved["dataset"]["root"] == str(data)
    assert ("observation.images.agentview" in saved["policy"]["input_features"]) == images

    eval_dir = tmp_path / "eval"
    obs_type = "pixels_agent_pos" if images else "environment_state_agent_pos"
    _run([_bin("lerobot-eval"), f"--policy.path={model_dir}", "--env.type=robosuite_precise",
          "--env.task=lift", "--env.robot=panda", f"--env.obs_type={obs_type}", "--env.episode_length=8",
          "--eval.n_episodes=2", "--eval.batch_size=2", "--eval.use_async_envs=false", "--policy.device=cpu",
          f"--output_dir={eval_dir}"], cwd=tmp_path)
    info = json.loads((eval_dir / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
    assert 0.0 <= info["overall"]["pc_success"] <= 100.0
    if not images:
        _heldout_eval_reads_lerobot_eval(model_dir, tmp_path)


def _heldout_eval_reads_lerobot_eval(model_dir: Path, tmp_path: Path) -> None:
    """benchmarks/policy_lowdim.py --heldout_rollouts: a real lerobot-eval run on the trained
    checkpoint, read back as one outcome per scene; a finished run is reused, not rerun."""
    import inspect

    from conftest import BENCHMARKS, load_benchmark
    from lerobot.scripts import lerobot_eval

    # the scenes are the seeds first_seed, first_seed + 1, ...: how lerobot-eval seeds each batch
    assert "start_seed + (batch_ix * env.num_envs), start_seed + ((batch_ix + 1) * env.num_envs)" in inspect.getsource(
        lerobot_eval.eval_policy)
    pl = load_benchmark(BENCHMARKS / "policy_lowdim.py")
    env = {"type": "robosuite_precise", "task": "lift", "robot": "panda", "obs_type": "environment_state_agent_pos",
           "episode_length": 8}
    dest, log = tmp_path / "heldout" / "run_from1002_n3", tmp_path / "heldout" / "run.log"
    scenes, ran_s = pl.heldout_eval(model_dir, env, 1002, 3, 3, dest, log)
    info = json.loads((dest / "eval_info.json").read_text())
    assert len(scenes) == 3 and all(isinstance(ok, bool) for ok in scenes) and ran_s > 0
    assert info["overall"]["n_episodes"] == 3
    assert 100.0 * sum(scenes) / 3 == pytest.approx(info["overall"]["pc_success"])
    assert "--seed=1002" in log.read_text() and "--eval.n_episodes=3" in log.read_text()
    assert pl.heldout_eval(model_dir, env, 1002, 3, 3, dest, log) == (scenes, None)
    assert log.read_text().count("$ ") == 1  # the second call read the finished run
    with pytest.raises(SystemExit, match="3 rollouts listed, 4 expected"):
        pl.heldout_eval(model_dir, env, 1002, 4, 3, dest, log)
    # other weights than the ones evaluated (a set retrained since): evaluated again
    source = dest / pl.HELDOUT_SOURCE
    source.write_text(source.read_text().replace(json.loads(source.read_text())["model_sha256"], "0" * 64))
    assert pl.heldout_eval(model_dir, env, 1002, 3, 3, dest, log)[1] > 0
    assert log.read_text().count("$ ") == 2


def test_our_policy_configs_normalise_the_object_state():
    """LeRobot's diffusion default leaves ENV features (observation.environment_state) raw; with
    NORMALIZATION_MAPPING the policy's preprocessor min-max normalises them as it does the state.
    If LeRobot starts normalising ENV by default, the first assertion says this workaround can go."""
    import torch
    from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

    from lerobot_precise_labels.training import NORMALIZATION_MAPPING

    assert "ENV" not in DiffusionConfig().normalization_mapping
    features = {OBS_ENV_STATE: PolicyFeature(FeatureType.ENV, (9,)), OBS_STATE: PolicyFeature(FeatureType.STATE, (10,))}
    stats = {OBS_ENV_STATE: {"min": torch.full((9,), -0.2), "max": torch.full((9,), 0.2)},
             OBS_STATE: {"min": torch.zeros(10), "max": torch.ones(10)},
             ACTION: {"min": torch.zeros(10), "max": torch.ones(10)}}
    batch = {OBS_ENV_STATE: torch.full((1, 9), 0.1), OBS_STATE: torch.full((1, 10), 0.5)}
    out = {}
    for name, mapping in (("default", None), ("ours", NORMALIZATION_MAPPING)):
        kw = {} if mapping is None else {"normalization_mapping": {k: NormalizationMode(v) for k, v in mapping.items()}}
        cfg = DiffusionConfig(input_features=features, output_features={ACTION: PolicyFeature(FeatureType.ACTION, (10,))},
                              device="cpu", **kw)
        pre, _ = make_pre_post_processors(cfg, dataset_stats=stats)
        out[name] = pre(dict(batch))
    torch.testing.assert_close(out["default"][OBS_ENV_STATE], batch[OBS_ENV_STATE])  # raw
    torch.testing.assert_close(out["ours"][OBS_ENV_STATE], torch.full((1, 9), 0.5))  # 0.1 in [-0.2, 0.2] -> 0.5
    torch.testing.assert_close(out["ours"][OBS_STATE], out["default"][OBS_STATE])  # the rest as LeRobot's
