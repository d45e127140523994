"""The protocol a plan gives the executors, and the episode loop every plan shares.

A plan (:class:`~lerobot_precise_labels.conversion.convert.ConversionPlan`,
:class:`~lerobot_precise_labels.labelling.transform.LabellingPlan`) is everything decided
before any episode is processed. A subclass says three things per episode: how many frames it
has and where its finished output lies (a one-episode shard dataset, a label file), as two
lists, and how to make that output. What is done, what is missing, skipping finished episodes on a rerun and counting
frames for the progress bar (``scale/progress.py``) are written once, here.
"""

from __future__ import annotations

from pathlib import Path

from lerobot_precise_labels.scale.progress import episode_progress, frames_done, progress_file


class EpisodePlan:
    """Base of the plans the executors run. Picklable: it holds paths and configs."""

    stage: str  # the command's name, in the executor's logs and errors
    source: object  # what the plan reads, in its repr
    out: Path  # the published dataset
    partial: Path  # ``<out>.partial``, where every episode's output and progress count go
    # per episode, set by the subclass: its number of frames, and the file or folder that exists
    # once it is finished (written under a temporary name and renamed, so that its existence
    # means it is complete)
    episode_lengths: list[int]
    outputs: list[Path]

    @property
    def num_episodes(self) -> int:
        return len(self.outputs)

    def episode_frames(self, episode: int) -> int:
        return self.episode_lengths[episode]

    def episode_output(self, episode: int) -> Path:
        return Path(self.outputs[episode])

    def run_episode(self, episode: int) -> None:
        """Make :meth:`episode_output` for ``episode``."""
        raise NotImplementedError

    def release(self) -> None:
        """Free what a worker cached between episodes (scenes, datasets)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.source} -> {self.out}, {self.num_episodes} episodes)"

    def missing(self) -> list[int]:
        """Episodes whose output is not finished yet."""
        return [e for e in range(self.num_episodes) if not Path(self.episode_output(e)).exists()]

    def total_frames(self) -> int:
        return sum(self.episode_frames(e) for e in range(self.num_episodes))

    def frames_done(self) -> int:
        """Frames of the finished episodes plus those the workers have reported of the ones they
        are on (``scale/progress.py``): what the command's progress bar shows."""
        return sum(self.episode_frames(e) if Path(self.episode_output(e)).exists()
                   else min(self.episode_frames(e), frames_done(progress_file(self.partial, e)))
                   for e in range(self.num_episodes))

    def process(self, episodes) -> list[int]:
        """Run those of ``episodes`` that are not finished; returns the ones run."""
        done = []
        for e in episodes:
            if not Path(self.episode_output(e)).exists():
                with episode_progress(progress_file(self.partial, e)):
                    self.run_episode(e)
                done.append(e)
        return done
