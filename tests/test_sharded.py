"""Sharded `convert` / `label` on datatrove: equal to a single-process run, idempotent, Slurm scripts.

One real 3-episode Lift (iiwa) file, 24 frames per episode at 128 px, is converted and
labelled once in a single process (one datatrove task) and once as shards (2 local workers,
3 or 2 tasks); the outputs must agree frame for frame, label for label and stat for stat.
Slurm is tested for what it would submit (no cluster here): the dry run's scripts, a fake
``sbatch`` on PATH, and the pickled array tasks run one by one as Slurm would run them.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
from pathlib import Path

import dill
import numpy as np
import pyarrow.parquet as pq
import pytest
from _demo_files import shorten_demo_file  # noqa: E402  (tests/ helper)
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_precise_labels.contract import LABEL_SUMMARY, SIDECAR, depth_key, rgb_key
from lerobot_precise_labels.conversion import (
    render_episode as render_module,  # where a shard's episodes render
)
from lerobot_precise_labels.conversion.convert import ConversionPlan, ConvertConfig, convert
from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset
from lerobot_precise_labels.scale.config import LocalScale, SlurmScale
from lerobot_precise_labels.scale.executors import ShardsFailed
from lerobot_precise_labels.scale.steps import shard_episodes
from lerobot_precise_labels.sim.generate import GenerateConfig, generate

SIZE_PX = 128
EPISODES = 3
FRAMES = 24


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    d = tmp_path_factory.mktemp("sharded_src")
    full = d / "lift_iiwa_full.hdf5"
    generate(GenerateConfig(task="lift", robot="iiwa", episodes=EPISODES, seed=21, output=full, workers=2,
                            reconstruction_size_px=SIZE_PX), show_progress=False)
    return shorten_demo_file(full, d / "lift_iiwa.hdf5", frames=FRAMES)


@pytest.fixture(scope="module")
def converted(source, tmp_path_factory):
    """The same input converted by one task in one process, and by 3 tasks on 2 worker processes."""
    d = tmp_path_factory.mktemp("sharded_convert")
    common = dict(input=source, repo_id="local/lift_hd", role="hd")
    single = convert(ConvertConfig(**common, output_root=d / "single", scale=LocalScale(tasks=1)), show_progress=False)
    sharded = convert(ConvertConfig(**common, output_root=d / "sharded", workers=2, scale=LocalScale(tasks=3)),
                      show_progress=False)
    return {"single": (d / "single", single), "sharded": (d / "sharded", sharded)}


@pytest.fixture(scope="module")
def labelled(converted, tmp_path_factory):
    d = tmp_path_factory.mktemp("sharded_label")
    src = converted["single"][0]
    single = label_dataset(LabelConfig(input_root=src, output_root=d / "single", scale=LocalScale(tasks=1)),
                           show_progress=False)
    sharded = label_dataset(LabelConfig(input_root=src, output_root=d / "sharded", workers=2,
                                        scale=LocalScale(tasks=2)), show_progress=False)
    return {"single": (d / "single", single), "sharded": (d / "sharded", sharded), "input": src, "dir": d}


def _tables(root: Path, sub: str) -> dict:
    return {p.relative_to(root).as_posix(): pq.read_table(p) for p in sorted((root / sub).rglob("*.parquet"))}


def _assert_same_tables(a: Path, b: Path, sub: str):
    ta, tb = _tables(a, sub), _tables(b, sub)
    assert ta and list(ta) == list(tb)
    for name in ta:
        assert ta[name].schema.equals(tb[name].schema), name
        assert ta[name].equals(tb[name]), f"{sub}/{name} differs"


def _assert_same_stats(a: Path, b: Path):
    sa, sb = (json.loads((r / "meta" / "stats.json").read_text()) for r in (a, b))
    assert sa.keys() == sb.keys()
    for key in sa:
        assert sa[key].keys() == sb[key].keys(), key
        for stat in sa[key]:
            np.testing.assert_allclose(np.asarray(sa[key][stat], dtype=np.float64),
                                       np.asarray(sb[key][stat], dtype=np.float64), rtol=1e-9, atol=0,
                                       err_msg=f"{key}/{stat}")


def test_shard_ranges_cover_every_episode_once():
    for n in (1, 3, 7, 100):
        for world in range(1, n + 1):
            ranges = [shard_episodes(n, r, world) for r in range(world)]
            assert [e for r in ranges for e in r] == list(range(n))
            assert all(len(r) >= 1 for r in ranges)


def test_scale_config_is_a_validated_choice():
    import draccus

    from lerobot_precise_labels.labelling.transform import LabelConfig

    def parse(*flags):
        return draccus.parse(LabelConfig, args=["--input_root=a", "--output_root=b", *flags]).scale

    assert isinstance(parse(), LocalScale) and parse("--scale.tasks=3").tasks == 3
    slurm = parse("--scale.type=slurm", "--scale.partition=cpu", "--scale.dry_run=true")
    assert isinstance(slurm, SlurmScale) and slurm.type == "slurm" and slurm.dry_run
    with pytest.raises(ValueError, match="partition"):
        SlurmScale()
    with pytest.raises(SystemExit):  # argparse: invalid choice 'ray'
        parse("--scale.type=ray")
    with pytest.raises(draccus.utils.ParsingError, match="dry_run"):  # a Slurm-only flag on the local executor
        parse("--scale.dry_run=true")
    with pytest.raises(ValueError, match="time"):
        SlurmScale(partition="cpu", time="two hours")
    with pytest.raises(ValueError, match="retries"):
        LocalScale(retries=-1)


def test_sharded_conversion_equals_single_process(converted):
    (a, sa), (b, sb) = converted["single"], converted["sharded"]
    assert sa == {**sb, "output_root": sa["output_root"]} and sa["episodes"] == EPISODES and sa["frames"] == EPISODES * FRAMES
    assert not a.with_name(a.name + ".partial").exists() and not b.with_name(b.name + ".partial").exists()
    assert json.loads((a / "meta" / "info.json").read_text()) == json.loads((b / "meta" / "info.json").read_text())
    assert json.loads((a / SIDECAR).read_text()) == json.loads((b / SIDECAR).read_text())
    _assert_same_tables(a, b, "data")  # every frame: state, action, audit columns, indices, timestamps
    _assert_same_tables(a, b, "meta")  # episodes (lengths, video offsets, per-episode stats) and tasks
    _assert_same_stats(a, b)
    videos = sorted(p.relative_to(a) for p in (a / "videos").rglob("*.mp4"))
    assert videos and videos == sorted(p.relative_to(b) for p in (b / "videos").rglob("*.mp4"))
    for video in videos:  # shards are stream-copied: the encoders' output is the same bytes
        assert (a / video).read_bytes() == (b / video).read_bytes(), video
    da, db = (LeRobotDataset("local/lift_hd", root=r, video_backend="pyav", depth_output_unit="m") for r in (a, b))
    assert da.num_frames == db.num_frames == EPISODES * FRAMES
    for key in (rgb_key("agentview"), depth_key("rig_front_left")):
        for i in range(0, da.num_frames, 5):  # every episode, start to end
            np.testing.assert_array_equal(da[i][key].numpy(), db[i][key].numpy(), err_msg=f"{key} frame {i}")


class _Spy:
    """Records which episodes each task was given and which were converted; can fail on demand."""

    def __init__(self, monkeypatch, fail_episode=None, fail_times=0, error=RuntimeError):
        self.tasks, self.converted, self.fail = [], [], {fail_episode: fail_times}
        real_process, real_convert = ConversionPlan.process, render_module.convert_episode

        def process(plan, episodes):
            self.tasks.append(list(episodes))
            return real_process(plan, episodes)

        def convert_episode(job):
            episode = int(Path(job.shard_dir).name.split("_")[1])
            self.converted.append(episode)
            if self.fail.get(episode, 0) > 0:
                self.fail[episode] -= 1
                raise error(f"injected failure in episode {episode}")
            return real_convert(job)

        monkeypatch.setattr(ConversionPlan, "process", process)
        monkeypatch.setattr(render_module, "convert_episode", convert_episode)


def _fast(source, out, **kw):  # policy views only: the shard logic is the same, three times faster
    return ConvertConfig(input=source, output_root=out, repo_id="local/fast", reconstruction_views=False, **kw)


def test_failed_shard_is_retried_alone(source, tmp_path, monkeypatch):
    spy = _Spy(monkeypatch, fail_episode=1, fail_times=1)
    summary = convert(_fast(source, tmp_path / "out", scale=LocalScale(tasks=3, retries=1)), show_progress=False)
    assert spy.tasks == [[0], [1], [2], [1]]  # the second attempt runs only the failed task
    assert spy.converted == [0, 1, 2, 1]
    assert summary["episodes"] == EPISODES and LeRobotDataset("local/fast", root=tmp_path / "out").num_episodes == 3


def test_a_failure_on_the_input_is_not_retried(source, tmp_path, monkeypatch):
    """An error about the input (a ValueError, as every input error of the package) repeats on
    every try: the shard is not run again, and the message says so."""
    spy = _Spy(monkeypatch, fail_episode=1, fail_times=99, error=ValueError)
    with pytest.raises(ShardsFailed, match=r"1 of 3 shards failed on their input \(not retried\): task 1, episodes "
                                           r"\[1\]: ValueError: injected failure in episode 1"):
        convert(_fast(source, tmp_path / "out", scale=LocalScale(tasks=3, retries=2)), show_progress=False)
    assert spy.tasks == [[0], [1], [2]] and spy.converted == [0, 1, 2]


def test_rerun_skips_finished_shards(source, tmp_path, monkeypatch):
    out = tmp_path / "out"
    partial = tmp_path / "out.partial"
    spy = _Spy(monkeypatch, fail_episode=1, fail_times=99)
    with pytest.raises(ShardsFailed, match=r"task 1: episodes \[1\]: injected failure in episode 1 \(log "):
        convert(_fast(source, out, scale=LocalScale(tasks=3, retries=0)), show_progress=False)
    assert spy.tasks == [[0], [1], [2]]
    shards = partial / "episodes"
    assert sorted(p.name for p in shards.iterdir()) == ["episode_000000", "episode_000002"]
    (completions,) = partial.glob("datatrove/convert_*/shards_3tasks/completions")
    assert sorted(p.name for p in completions.iterdir()) == ["00000", "00002"]
    before = {p: p.stat().st_mtime_ns for p in (shards / "episode_000000").rglob("*")}
    with pytest.raises(FileExistsError, match="--resume"):
        convert(_fast(source, out, scale=LocalScale(tasks=3)), show_progress=False)

    # episode 2's shard is lost (its task's completion marker is stale): it is redone too
    shutil.rmtree(shards / "episode_000002")
    spy.tasks.clear(), spy.converted.clear()
    spy.fail[1] = 0
    seen = {}
    real_finish = ConversionPlan.finish

    def finish(plan):
        seen.update({p: p.stat().st_mtime_ns for p in (shards / "episode_000000").rglob("*")})
        return real_finish(plan)

    monkeypatch.setattr(ConversionPlan, "finish", finish)
    summary = convert(_fast(source, out, resume=True, scale=LocalScale(tasks=3)), show_progress=False)
    assert sorted(spy.converted) == [1, 2]  # task 0 was skipped by its completion marker
    assert [0] not in spy.tasks
    assert seen == before  # the finished shard was not rewritten
    assert summary["frames"] == EPISODES * FRAMES and not partial.exists()


def test_sharded_labelling_equals_single_process(labelled):
    (a, sa), (b, sb) = labelled["single"], labelled["sharded"]
    # each dataset is named after its own output root (label's default repo_id)
    assert sa == {**sb, "output_root": sa["output_root"], "repo_id": sa["repo_id"]} and sa["frames"] == EPISODES * FRAMES
    assert sa["repo_id"] == f"local/{Path(sa['output_root']).name}" != sb["repo_id"]
    ta, tb = _tables(a, "data"), _tables(b, "data")
    label_columns = ["observation.state", "action", "audit.state_source", "label.fitness", "label.rmse_m",
                     "label.num_points", "label.reinitialised", "label.flagged"]
    for name in ta:
        for column in label_columns:
            assert ta[name].column(column).equals(tb[name].column(column)), column
    _assert_same_tables(a, b, "data")
    _assert_same_tables(a, b, "meta")
    _assert_same_stats(a, b)
    assert (a / LABEL_SUMMARY).read_text() == (b / LABEL_SUMMARY).read_text()


def _sbatch_directives(script: str) -> dict:
    lines = [ln[len("#SBATCH --"):] for ln in script.splitlines() if ln.startswith("#SBATCH --")]
    return dict(ln.split("=", 1) if "=" in ln else (ln, "") for ln in lines)


def test_slurm_conversion_scripts(source, tmp_path, monkeypatch):
    """What a Slurm conversion would submit: dry run first, then through a fake sbatch."""
    out, logs = tmp_path / "out", tmp_path / "slurm_logs"
    scale = dict(partition="cpu", account="proj", tasks=2, cpus_per_task=8, mem_per_cpu_gb=3,
                 time="01:30:00", max_concurrent=2, logging_dir=logs, env_command="source /opt/env/bin/activate")
    res = convert(_fast(source, out, scale=SlurmScale(**scale, dry_run=True)), show_progress=False)
    assert res["submitted"] is False and res["tasks"] == 2 and res["episodes"] == EPISODES
    assert [s["job_id"] for s in res["sbatch"]] == ["@JOB1@", "@JOB2@", "@JOB3@", "@JOB4@"]
    shards, shard_stats, finish, finish_stats = res["sbatch"]
    root = Path(res["logging_dir"])
    assert root.parent == logs.resolve() and root.name.startswith("convert_")

    script = Path(shards["path"]).read_text()
    d = _sbatch_directives(script)
    assert d["partition"] == "cpu" and d["account"] == "proj" and d["array"] == "0-1%2"  # 2 tasks, 2 at once
    assert d["cpus-per-task"] == "8" and d["mem-per-cpu"] == "3G" and d["time"] == "01:30:00"
    assert d["job-name"] == "lpl_convert" and "requeue" in d and "qos" not in d
    assert "source /opt/env/bin/activate" in script
    assert f"srun  -l -n 1 launch_pickled_pipeline {root / 'shards_2tasks' / 'executor.pik'}" in script
    assert shards["sbatch_args"] == ["--export=ALL,RUN_OFFSET=0"]

    fd = _sbatch_directives(Path(finish["path"]).read_text())
    assert fd["array"] == "0-0" and fd["job-name"] == "lpl_convert_finish" and fd["partition"] == "cpu"
    assert f"launch_pickled_pipeline {root / 'finish' / 'executor.pik'}" in Path(finish["path"]).read_text()
    assert finish["sbatch_args"] == ["--export=ALL,RUN_OFFSET=0", "--dependency=afterok:@JOB1@"]
    assert _sbatch_directives(Path(shard_stats["path"]).read_text())["dependency"] == "afterok:@JOB1@"
    assert "merge_stats" in Path(finish_stats["path"]).read_text()

    # the pickled executors are what the array tasks will run: 2 shards of the 3 episodes
    with open(root / "shards_2tasks" / "executor.pik", "rb") as f:
        executor = dill.load(f)
    assert executor.world_size == 2 and executor.pipeline[0].plan.num_episodes == EPISODES
    assert json.loads((root / "shards_2tasks" / "ranks_to_run.json").read_text()) == [0, 1]
    assert not out.exists() and (tmp_path / "out.partial" / "job.json").exists()  # prepared, nothing run

    # submitted for real: datatrove calls sbatch (a fake one here) with the same scripts
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    calls = tmp_path / "sbatch_calls.jsonl"
    (bin_dir / "sbatch").write_text(f"""#!/usr/bin/env python3
import json, sys
args = sys.argv[1:]
script = open(args[-1]).read() if args and not args[-1].startswith("-") else sys.stdin.read()
with open({str(calls)!r}, "a") as f:
    f.write(json.dumps({{"args": [a for a in args if a.startswith("-")], "script": script}}) + "\\n")
n = sum(1 for _ in open({str(calls)!r}))
print(1000 + n if "--parsable" in args else f"Submitted batch job {{1000 + n}}")
""")
    (bin_dir / "sbatch").chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    real = convert(_fast(source, out, resume=True, scale=SlurmScale(**scale)), show_progress=False)
    assert real["submitted"] is True and real["shards_job_id"] == "1001" and real["finish_job_id"] == "1003"
    submitted = [json.loads(line) for line in calls.read_text().splitlines()]
    assert [c["args"] for c in submitted] == [["--export=ALL,RUN_OFFSET=0"], [],
                                              ["--export=ALL,RUN_OFFSET=0", "--dependency=afterok:1001"], []]
    assert submitted[0]["script"] == script  # the dry run showed exactly what is submitted

    # submit.sh (from the dry run) submits the same chain with real job ids
    calls.unlink()
    subprocess.run(["bash", res["submit_script"]], check=True, capture_output=True)
    by_hand = [json.loads(line) for line in calls.read_text().splitlines()]
    assert [c["args"] for c in by_hand] == [["--parsable", "--export=ALL,RUN_OFFSET=0"], ["--parsable"],
                                            ["--parsable", "--export=ALL,RUN_OFFSET=0", "--dependency=afterok:1001"],
                                            ["--parsable"]]
    assert _sbatch_directives(by_hand[1]["script"])["dependency"] == "afterok:1001"
    assert by_hand[0]["script"] == script


def test_slurm_labelling_tasks_run_as_slurm_would(labelled, monkeypatch):
    """Each array task is the pickled executor run with SLURM_ARRAY_TASK_ID set; then the finishing job."""
    import datatrove.executor.slurm as datatrove_slurm

    d = labelled["dir"]
    out = d / "slurm"
    res = label_dataset(LabelConfig(input_root=labelled["input"], output_root=out, scale=SlurmScale(
        partition="cpu", tasks=3, dry_run=True)), show_progress=False)
    root = Path(res["logging_dir"])
    assert root.parent == d / "slurm.slurm"  # default: beside the output, kept after the run
    assert _sbatch_directives(Path(res["sbatch"][0]["path"]).read_text())["array"] == "0-2"

    monkeypatch.setattr(datatrove_slurm, "expand_slurm_nodelist", lambda nodelist: ["node1"])
    monkeypatch.setenv("SLURM_NODELIST", "node1")
    for var in ("DATATROVE_NODE_RANK", "DATATROVE_EXECUTOR", "DATATROVE_NODE_IPS", "DATATROVE_CPUS_PER_TASK",
                "DATATROVE_MEM_PER_CPU", "DATATROVE_GPUS_ON_NODE"):
        monkeypatch.setenv(var, "")
    previous = signal.getsignal(signal.SIGUSR1)
    try:
        for folder, array_ids in (("shards_3tasks", (2, 0, 1)), ("finish", (0,))):
            for task_id in array_ids:  # any order, as the scheduler pleases
                monkeypatch.setenv("SLURM_ARRAY_TASK_ID", str(task_id))
                with open(root / folder / "executor.pik", "rb") as f:
                    dill.load(f).run()
    finally:
        signal.signal(signal.SIGUSR1, previous)
    result = json.loads((root / "result.json").read_text())
    single, summary = labelled["single"]
    assert result == {**summary, "output_root": str(out), "repo_id": f"local/{out.name}"}
    assert not out.with_name(out.name + ".partial").exists()
    _assert_same_tables(single, out, "data")
    _assert_same_stats(single, out)


def test_conversion_without_any_video(source, converted, tmp_path):
    """--reconstruction_views=false --policy_views=false (the low-dim benchmarks' TD sets): no
    video feature or file, and the state, action and environment state equal a full conversion's."""
    from lerobot_precise_labels.contract import ACTION_KEY, ENVIRONMENT_STATE_KEY, STATE_KEY

    out = tmp_path / "novideo"
    convert(_fast(source, out, policy_views=False), show_progress=False)
    ds = LeRobotDataset("local/fast", root=out)
    assert ds.meta.video_keys == [] and not (out / "videos").exists()
    full = LeRobotDataset("local/lift_hd", root=converted["single"][0])
    assert ds.num_frames == full.num_frames > 0 and ds.num_episodes == EPISODES
    for key in (STATE_KEY, ACTION_KEY, ENVIRONMENT_STATE_KEY):
        assert key in ds.features
        np.testing.assert_array_equal(np.stack(ds.hf_dataset[key]), np.stack(full.hf_dataset[key]), err_msg=key)
