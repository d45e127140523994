"""datatrove pipeline steps: a shard of episodes, and the step that finishes the dataset.

A *plan* (:class:`~lerobot_precise_labels.conversion.convert.ConversionPlan` or
:class:`~lerobot_precise_labels.labelling.transform.LabellingPlan`, both ``scale/plan.py``'s
:class:`~lerobot_precise_labels.scale.plan.EpisodePlan`) says what every episode
becomes and where its output goes (a one-episode shard dataset, or a label file); the steps
only decide which episodes a task does. Each episode's output is written to a temporary name
and renamed when complete, and an episode whose output exists is skipped, so a task can be
run again at any time (after a crash, a preemption, or with another number of tasks).
"""

from __future__ import annotations

import json
from pathlib import Path

from datatrove.pipeline.base import PipelineStep
from datatrove.utils.logging import logger

from lerobot_precise_labels.compat import datatrove_quiet, ffmpeg_quiet, lerobot_bars_quiet
from lerobot_precise_labels.scale.processes import die_with_parent

# here because every worker process imports this module (unpickling its pipeline) before it runs
die_with_parent()
datatrove_quiet.install()
ffmpeg_quiet.install()
lerobot_bars_quiet.install()


def shard_episodes(num_episodes: int, rank: int, world_size: int) -> range:
    """The contiguous range of episodes that task ``rank`` of ``world_size`` processes."""
    return range(rank * num_episodes // world_size, (rank + 1) * num_episodes // world_size)


DETERMINISTIC_FAILURES = "failed_on_input"  # <partial>/failed_on_input/<rank>: the error, one file per task


def mark_deterministic_failure(partial: Path, rank: int, message: str) -> None:
    folder = Path(partial) / DETERMINISTIC_FAILURES
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{rank:05d}").write_text(message)


def deterministic_failures(partial: Path, ranks: list[int]) -> dict[int, str]:
    """The errors of those ``ranks`` that failed on their input (see :class:`EpisodeShard`)."""
    folder = Path(partial) / DETERMINISTIC_FAILURES
    return {r: (folder / f"{r:05d}").read_text() for r in ranks if (folder / f"{r:05d}").exists()}


class EpisodeShard(PipelineStep):
    """Task ``rank``: convert (or label) its range of episodes, skipping finished ones."""

    type = "LeRobot"

    def __init__(self, plan):
        self.name = f"{plan.stage} episodes"
        super().__init__()
        self.plan = plan

    def run(self, data=None, rank: int = 0, world_size: int = 1):
        episodes = shard_episodes(self.plan.num_episodes, rank, world_size)
        with self.track_time(unit="task"):
            try:
                done = self.plan.process(episodes)
            except ValueError as e:
                # an error about the input (ours all derive from ValueError) repeats on every try:
                # recorded, so that the executor does not run the shard again
                mark_deterministic_failure(self.plan.partial, rank, f"{type(e).__name__}: {e}")
                raise
        logger.info(f"{self.plan.stage} task {rank}/{world_size}: episodes {list(episodes)}, "
                    f"{len(done)} processed, {len(episodes) - len(done)} already finished")
        self.stat_update("episodes", value=len(done), unit="task")
        self.stat_update("episodes_skipped", value=len(episodes) - len(done), unit="task")
        self.stat_update("frames", value=sum(self.plan.episode_frames(e) for e in done), unit="task")


class FinishDataset(PipelineStep):
    """The one task after all shards: aggregate (convert) or write the labelled dataset (label).

    Used on Slurm, as a job that depends on the shards' array; locally the same
    ``plan.finish()`` runs in the calling process once the executor returns.
    """

    type = "LeRobot"

    def __init__(self, plan, result_path: str | Path):
        self.name = f"{plan.stage} finish"
        super().__init__()
        self.plan, self.result_path = plan, str(result_path)

    def run(self, data=None, rank: int = 0, world_size: int = 1):
        result = self.plan.finish()
        Path(self.result_path).write_text(json.dumps(result, indent=1))
        logger.info(f"{self.plan.stage} finished: {json.dumps(result)}")
