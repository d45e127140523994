"""`report`: the paper's numbers (best, mean of the best 10 consecutive evaluations, where that
window starts) from run directories laid out the way LeRobot 0.6.1 writes them:

* ``lerobot-eval --output_dir=<run>/eval/<step>`` -> ``<run>/eval/<step>/eval_info.json`` =
  ``{"per_task": [...], "per_group": {...}, "overall": {...}}`` (``eval_main`` / ``eval_policy_all``)
  and ``<run>/eval/<step>/videos/<group>_<id>/eval_episode_<i>.mp4``;
* ``lerobot-train`` -> ``<run>/checkpoints/<step:06d>/pretrained_model/{config.json,
  model.safetensors, train_config.json, ...}``, ``<run>/checkpoints/<step>/training_state/``,
  ``<run>/checkpoints/last -> <step>``, training-time eval videos in
  ``<run>/eval/videos_step_<step>/`` and its evaluations only in the console log, whose lines
  are copied from a real smoke run of recipes/smoke/lift_smoke.yaml.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from lerobot_precise_labels.training.report import (
    ReportConfig,
    best_window,
    build_report,
    find_eval_infos,
    format_markdown,
    parse_train_log,
    read_eval_info,
)

GROUP = "robosuite_precise"


def _eval_info(pc: float, n: int = 50, videos_dir: Path | None = None) -> dict:
    """What lerobot-eval 0.6.1 writes (eval_policy_all's return value, dumped by eval_main)."""
    k = round(pc * n / 100)
    successes = [True] * k + [False] * (n - k)
    rewards = [1.0 if s else 0.0 for s in successes]
    videos = [str(videos_dir / f"{GROUP}_0" / f"eval_episode_{i}.mp4") for i in range(min(n, 10))] if videos_dir else []
    agg = {"avg_sum_reward": sum(rewards) / n, "avg_max_reward": sum(rewards) / n, "pc_success": pc, "n_episodes": n}
    return {
        "per_task": [{"task_group": GROUP, "task_id": 0,
                      "metrics": {"sum_rewards": rewards, "max_rewards": rewards, "successes": successes,
                                  "video_paths": videos, "predicted_video_paths": []}}],
        "per_group": {GROUP: {**agg, "video_paths": videos, "predicted_video_paths": []}},
        "overall": {**agg, "eval_s": 123.4, "eval_ep_s": 2.468, "video_paths": videos, "predicted_video_paths": []},
    }


def _write_eval(out_dir: Path, pc: float, n: int = 50) -> None:
    videos = out_dir / "videos"
    (videos / f"{GROUP}_0").mkdir(parents=True)
    (videos / f"{GROUP}_0" / "eval_episode_0.mp4").write_bytes(b"")
    (out_dir / "eval_info.json").write_text(json.dumps(_eval_info(pc, n, videos), indent=2))


def _train_config(name: str, task: str, dataset_root: Path, batch_size: int, steps: int, output_dir: Path) -> dict:
    """The keys of a saved train_config.json the report reads (the real file holds every field)."""
    return {"dataset": {"repo_id": f"local/{name}", "repo_type": "dataset", "root": str(dataset_root), "episodes": None},
            "env": {"type": GROUP, "task": task, "fps": 20, "robot": "panda", "episode_length": 500,
                    "obs_type": "pixels_agent_pos", "image_size_px": 84},
            "policy": {"type": "diffusion", "n_obs_steps": 2, "device": "cuda", "push_to_hub": False},
            "output_dir": str(output_dir), "job_name": name, "resume": False, "seed": 1000,
            "num_workers": 8, "batch_size": batch_size, "steps": steps, "env_eval_freq": 100,
            "log_freq": 200, "save_checkpoint": True, "save_freq": 500,
            "eval": {"n_episodes": 50, "batch_size": 10, "use_async_envs": True}}


def _write_checkpoint(run: Path, step: int, steps: int, cfg: dict) -> None:
    ckpt = run / "checkpoints" / f"{step:0{max(6, len(str(steps)))}d}"
    pm = ckpt / "pretrained_model"
    pm.mkdir(parents=True)
    (pm / "config.json").write_text(json.dumps({"type": "diffusion"}))
    (pm / "model.safetensors").write_bytes(b"")
    (pm / "train_config.json").write_text(json.dumps(cfg, indent=4))
    (ckpt / "training_state").mkdir()
    (ckpt / "training_state" / "training_step.json").write_text(json.dumps({"step": step}))
    last = run / "checkpoints" / "last"
    if last.is_symlink():
        last.unlink()
    last.symlink_to(ckpt.name)


def _dataset(root: Path, frames: int, episodes: int) -> None:
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v3.0", "total_episodes": episodes,
                                                          "total_frames": frames, "fps": 20}))


SQUARE_200HD = [0, 10, 30, 20, 40, 50, 60, 54, 70, 66, 80, 0]  # at steps 100..1200
# windows of 10: [0..9] mean 40.0, [1..10] mean 48.0, [2..11] mean 47.0 -> best starts at step 200
SQUARE_0HD = [20, 40, 30]  # lerobot-eval outputs only: 3 < 10 evaluations


def _log_text(output_dir: Path, batch_size: int, frames: int, evals: list[tuple[int, float]]) -> str:
    """A lerobot-train console log: lines as LeRobot 0.6.1 prints them (tqdm bars glued in by \\r)."""
    lines = [
        f"INFO 2026-12-13 11:18:36 ot_train.py:272 {{'batch_size': {batch_size},",
        " 'dataset': {'episodes': None,",
        " 'eval': {'batch_size': 10,",
        f"INFO 2026-12-13 11:18:37 ot_train.py:434 Output dir: {output_dir}",
        f"INFO 2026-12-13 11:18:37 ot_train.py:442 dataset.num_frames={frames} ({frames})",
        "INFO 2026-12-13 11:18:37 ot_train.py:443 dataset.num_episodes=250",
    ]
    for step, pc in evals:
        lines += [
            f"Training:  25%|##5       | {step}/4000 [00:02<00:07,  2.65s/step]INFO 2026-12-13 11:18:40 ot_train.py:641 "
            f"step:{step} smpl:{step * batch_size} ep:0 epch:{step * batch_size / frames:.2f} loss:1.023 grdn:3.866",
            f"INFO 2026-12-13 11:18:44 ot_train.py:718 Eval policy at step {step}",
            "Stepping through eval batches: 100%|##########| 5/5 [00:06<00:00, running_success_rate=0.0%]\r"
            f"INFO 2026-12-13 11:18:51 ot_train.py:738 Suite per_task aggregated: [{{'task_group': '{GROUP}', "
            "'task_id': 0, 'metrics': {'sum_rewards': [0.0], 'max_rewards': [0.0], 'successes': [False], "
            "'video_paths': [], 'predicted_video_paths': []}}]",
            f"INFO 2026-12-13 11:18:51 ot_train.py:738 Suite per_group aggregated: {{'{GROUP}': {{'avg_sum_reward': "
            f"0.0, 'avg_max_reward': 0.0, 'pc_success': {pc}, 'n_episodes': 50, 'video_paths': [], "
            "'predicted_video_paths': []}}",
            "INFO 2026-12-13 11:18:51 ot_train.py:738 Suite overall aggregated: {'avg_sum_reward': 0.0, "
            f"'avg_max_reward': 0.0, 'pc_success': {pc}, 'n_episodes': 50, 'eval_s': 7.35, 'eval_ep_s': 0.147, "
            f"'video_paths': ['{output_dir}/eval/videos_step_{step:06d}/{GROUP}_0/eval_episode_0.mp4'], "
            "'predicted_video_paths': []}",
        ]
    lines.append("INFO 2026-12-13 11:18:51 ot_train.py:770 End of training")
    return "\n".join(lines) + "\n"


STACK_LOG = [30.0, 42.0, 38.0, 50.0, 46.0, 48.0, 52.0, 44.0, 40.0, 36.0, 34.0]  # steps 400, 800, ...


@pytest.fixture
def runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    train = tmp_path / "outputs" / "train"
    # 1. a lerobot-train run, each checkpoint evaluated afterwards with lerobot-eval
    name = "square_d0_50td_200hd"
    run1 = train / name
    _dataset(tmp_path / "data" / "mix" / name, frames=6400, episodes=250)  # epoch = step * 64 / 6400
    cfg = _train_config(name, "square_d0", Path("data/mix") / name, 64, 1200, run1)
    for step in (500, 1000, 1200):
        _write_checkpoint(run1, step, 1200, cfg)
    (run1 / "eval" / "videos_step_000100" / f"{GROUP}_0").mkdir(parents=True)  # training-time eval videos
    for i, pc in enumerate(SQUARE_200HD):
        _write_eval(run1 / "eval" / f"{(i + 1) * 100:06d}", pc)
    # 2. a bare folder of lerobot-eval outputs named after the mix (no config, no log)
    run2 = tmp_path / "evals" / "square_d0_50td_0hd"
    for step, pc in zip((2000, 4000, 6000), SQUARE_0HD, strict=True):
        _write_eval(run2 / f"{step:06d}", pc)
    # 3. a lerobot-train run evaluated during training only: its console log, tee'd next to it
    name3 = "stack_d0_0td_200hd"
    run3 = train / name3
    cfg3 = _train_config(name3, "stack_d0", Path("data/mix") / name3, 64, 4400, run3)  # dataset not on disk
    _write_checkpoint(run3, 4400, 4400, cfg3)
    evals3 = [((i + 1) * 400, pc) for i, pc in enumerate(STACK_LOG)]
    evals3.insert(3, (1600, 99.0))  # a resumed run evaluates step 1600 again: the later line counts
    (train / f"{name3}.log").write_text(_log_text(run3, 64, 38400, evals3))
    return tmp_path, run1, run2, run3


def test_read_eval_info_uses_overall(tmp_path):
    _write_eval(tmp_path / "e", 34.0)
    assert read_eval_info(tmp_path / "e" / "eval_info.json") == (34.0, 50)
    old = {"per_episode": [{"episode_ix": 0, "success": True}, {"episode_ix": 1, "success": False}],
           "aggregated": {"avg_sum_reward": 1.0, "avg_max_reward": 1.0, "pc_success": 50.0, "eval_s": 1.0}}
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert read_eval_info(tmp_path / "old.json") == (50.0, 2)
    (tmp_path / "bad.json").write_text(json.dumps({"per_task": []}))
    with pytest.raises(ValueError, match="pc_success"):
        read_eval_info(tmp_path / "bad.json")


def test_best_window():
    assert best_window([float(v) for v in SQUARE_200HD], 10) == (1, 10, 48.0)
    assert best_window([1.0, 3.0, 3.0, 1.0, 3.0, 3.0], 2) == (1, 2, 3.0)  # ties: the earliest window
    assert best_window([20.0, 40.0, 30.0], 10) == (0, 3, 30.0)
    with pytest.raises(ValueError):
        best_window([], 10)


def test_finds_evaluations_by_step_and_ignores_training_videos(runs):
    _, run1, _, _ = runs
    evals = find_eval_infos(run1)
    assert [e.step for e in evals] == [100 * (i + 1) for i in range(12)]
    assert [e.pc_success for e in evals] == SQUARE_200HD
    assert {e.n_episodes for e in evals} == {50}
    assert os.path.islink(run1 / "checkpoints" / "last")


def test_parse_train_log(runs):
    tmp, _, _, run3 = runs
    log = parse_train_log(tmp / "outputs" / "train" / "stack_d0_0td_200hd.log")
    assert [e.step for e in log.evaluations] == [400 * (i + 1) for i in range(11)]
    assert [e.pc_success for e in log.evaluations] == STACK_LOG  # step 1600 = its later evaluation
    assert (log.num_frames, log.batch_size, log.output_dir) == (38400, 64, run3)


def test_report_table_json_and_png(runs, capsys):
    tmp, run1, run2, run3 = runs
    png = tmp / "report" / "curves.png"
    cfg = ReportConfig(runs=[run3, run1, run2], plot=png)
    report = build_report(cfg)
    rows = {r["name"]: r for r in report["runs"]}
    # paper order: task by first appearance (stack first here), then the mixes' column order
    assert [r["name"] for r in report["runs"]] == ["stack_d0_0td_200hd", "square_d0_50td_0hd", "square_d0_50td_200hd"]

    r1 = rows["square_d0_50td_200hd"]
    assert (r1["task"], r1["mix"], r1["source"], r1["n_evals"]) == ("square_d0", "50 TD + 200 HD", "eval_info", 12)
    assert (r1["best"], r1["best_step"], r1["best_epoch"]) == (80.0, 1100, 11.0)
    assert (r1["window"], r1["window_mean"], r1["window_start_step"], r1["window_start_epoch"]) == (10, 48.0, 200, 2.0)
    assert r1["note"] is None and r1["episodes_per_eval"] == [50] and (r1["num_frames"], r1["batch_size"]) == (6400, 64)

    r2 = rows["square_d0_50td_0hd"]
    assert (r2["task"], r2["mix"], r2["n_evals"], r2["best"], r2["best_step"]) == ("square_d0", "50 TD + 0 HD", 3, 40.0, 4000)
    assert (r2["window"], r2["window_mean"], r2["window_start_step"], r2["window_start_epoch"]) == (3, 30.0, 2000, None)
    assert r2["note"] == "only 3 evaluations: window = all 3"

    r3 = rows["stack_d0_0td_200hd"]
    assert (r3["task"], r3["mix"], r3["source"], r3["n_evals"]) == ("stack_d0", "0 TD + 200 HD", "log", 11)
    # windows of 10 over STACK_LOG: mean 42.6 from step 400, 43.0 from step 800
    assert (r3["best"], r3["best_step"]) == (52.0, 2800)
    assert r3["window_mean"] == pytest.approx(43.0) and r3["window_start_step"] == 800
    assert r3["window_start_epoch"] == pytest.approx(800 * 64 / 38400)

    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and report["plot"] == str(png)

    md = format_markdown(report)
    assert "| Task | Mix | Best (%) | Best-10 mean (%) | Window starts at epoch | Evaluations |" in md
    assert "| square_d0 | 50 TD + 200 HD | 80.0 | 48.0 | 2.00 (step 200) | 12 x 50 ep |" in md
    assert "| square_d0 | 50 TD + 0 HD | 40.0 | 30.0 † | step 2000 | 3 x 50 ep |" in md
    assert "only 3 evaluations: window = all 3" in md

    # the CLI subcommand, JSON output
    from lerobot_precise_labels.cli import main

    main(["report", f"--runs=[{run1},{run2}]", "--json=true", f"--plot={tmp / 'cli.png'}"])
    out = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in out["runs"]] == ["square_d0_50td_0hd", "square_d0_50td_200hd"]
    assert out["runs"][1]["window_mean"] == 48.0 and (tmp / "cli.png").exists()


def test_log_given_directly_and_source_choice(runs):
    tmp, run1, _, _ = runs
    log = tmp / "outputs" / "train" / "stack_d0_0td_200hd.log"
    r = build_report(ReportConfig(runs=[log], plot=None))["runs"][0]
    assert (r["name"], r["source"], r["n_evals"], r["best"]) == ("stack_d0_0td_200hd", "log", 11, 52.0)
    with pytest.raises(ValueError, match="no evaluations found"):
        build_report(ReportConfig(runs=[run1], source="log", plot=None))  # run1 has no training log


def test_curves_against_steps(runs, monkeypatch):
    """``plot_x="step"`` draws a panel against training steps even where its epochs are known
    (the default draws epochs there)."""
    import matplotlib.axes

    tmp, run1, _, _ = runs
    drawn = []
    real_plot = matplotlib.axes.Axes.plot

    def record(self, xs, ys, **kw):
        drawn.append(list(xs))
        return real_plot(self, xs, ys, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", record)
    (row,) = build_report(ReportConfig(runs=[run1], plot=tmp / "epochs.png"))["runs"]
    (row_by_step,) = build_report(ReportConfig(runs=[run1], plot=tmp / "steps.png", plot_x="step"))["runs"]
    assert (tmp / "steps.png").exists() and row_by_step == row
    assert drawn[0] == [p["epoch"] for p in row["curve"]] == [1.0 * k for k in range(1, 1 + len(row["curve"]))]
    assert drawn[1] == [p["step"] for p in row["curve"]] == [100 * k for k in range(1, 1 + len(row["curve"]))]
    with pytest.raises(ValueError, match="--plot_x must be epoch or step, got 'time'"):
        ReportConfig(runs=[run1], plot_x="time")


def test_errors(tmp_path):
    with pytest.raises(ValueError, match="--runs is empty"):
        ReportConfig(runs=[])
    with pytest.raises(FileNotFoundError):
        build_report(ReportConfig(runs=[tmp_path / "nope"], plot=None))
    _write_eval(tmp_path / "run" / "eval" / "latest", 10.0)
    with pytest.raises(ValueError, match="cannot tell the training step"):
        build_report(ReportConfig(runs=[tmp_path / "run"], plot=None))
