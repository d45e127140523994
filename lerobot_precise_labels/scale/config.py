"""Where `convert` and `label` run their shards of episodes: ``--scale.type=local|slurm`` and ``--scale.*``.

Kept free of heavy imports (datatrove is imported only when a run starts), so that the
subcommands' ``--help`` stays fast.
"""

from __future__ import annotations

import re
import uuid
from dataclasses import dataclass
from pathlib import Path

import draccus

from lerobot_precise_labels.checks import require_at_least

_TIME = re.compile(r"(\d+-)?\d{1,3}:\d{2}(:\d{2})?|\d+")


@dataclass
class ScaleConfig(draccus.ChoiceRegistry):
    """Shards of episodes on HF datatrove, a draccus choice: ``--scale.type=local`` (default,
    :class:`LocalScale`) or ``--scale.type=slurm`` (:class:`SlurmScale`)."""

    # number of shards (datatrove tasks); shard r takes a contiguous range of episodes.
    # Default: one shard per episode (a failure costs one episode; on Slurm each task pays
    # the start-up, a few seconds, so choose fewer for many short episodes)
    tasks: int | None = None
    # datatrove's logs, per-task logs, stats and completion markers (what makes a re-run skip
    # finished shards). Default: inside <output_root>.partial/ (local; removed with it when the
    # dataset is complete) or <output_root>.slurm/ (Slurm; kept: it holds the scripts and logs)
    logging_dir: Path | None = None

    @classmethod
    def default_choice_name(cls) -> str:
        return "local"

    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)

    def __post_init__(self):
        if self.logging_dir is not None:
            self.logging_dir = Path(self.logging_dir)
        if self.tasks is not None and self.tasks < 1:
            raise ValueError(f"--scale.tasks must be >= 1, got {self.tasks}")


@ScaleConfig.register_subclass("local")
@dataclass
class LocalScale(ScaleConfig):
    """datatrove's LocalPipelineExecutor: ``--workers`` processes on this machine."""

    # shards that failed are run again (only they) this many times before giving up
    retries: int = 1

    def __post_init__(self):
        super().__post_init__()
        require_at_least("--scale.retries", self.retries, 0)


@ScaleConfig.register_subclass("slurm")
@dataclass
class SlurmScale(ScaleConfig):
    """datatrove's SlurmPipelineExecutor: one array task per shard, then one job that
    aggregates (convert) or writes the labelled dataset (label) once all shards succeeded."""

    partition: str | None = None  # required
    account: str | None = None
    qos: str | None = None
    cpus_per_task: int = 4  # one process per task: rendering + threaded video encoding
    mem_per_cpu_gb: int = 4
    time: str = "04:00:00"  # per task (HH:MM:SS or D-HH:MM:SS)
    job_name: str | None = None  # default: lpl_<convert|label>
    max_concurrent: int = -1  # at most this many array tasks at once (the sbatch array throttle); -1: no limit
    # shell line(s) that prepare the job's environment; default: activate the Python
    # environment running this command (it must be visible from the compute nodes)
    env_command: str | None = None
    requeue: bool = True  # preempted tasks are requeued (datatrove: SIGUSR1 -> scontrol requeue)
    # write the sbatch scripts and submit.sh (what would be submitted) without calling sbatch
    dry_run: bool = False

    def __post_init__(self):
        super().__post_init__()
        if not self.partition:
            raise ValueError("--scale.type=slurm needs --scale.partition=NAME (sinfo lists them)")
        if self.cpus_per_task < 1 or self.mem_per_cpu_gb < 1:
            raise ValueError("--scale.cpus_per_task and --scale.mem_per_cpu_gb must be >= 1")
        if not _TIME.fullmatch(self.time):
            raise ValueError(f"--scale.time must be a Slurm time limit (HH:MM:SS, D-HH:MM:SS), got {self.time!r}")
        if self.max_concurrent == 0 or self.max_concurrent < -1:
            raise ValueError(f"--scale.max_concurrent must be -1 (no limit) or >= 1, got {self.max_concurrent}")


def attempt_id(partial: Path) -> str:
    """The id of the run that owns ``partial`` (created with it, kept across resumes).

    It names the executors' logging folders, so completion markers of an earlier, deleted run
    can never make a fresh run skip work.
    """
    path = Path(partial) / "run_id"
    if not path.exists():
        path.write_text(uuid.uuid4().hex[:8])
    return path.read_text().strip()
