"""Demonstrations in the robomimic / MimicGen HDF5 layout: the record of one episode, writing it
resumably and atomically, and the demo order readers use (conversion/sources.py validates a file).

Layout::

    data                attrs: env_args (JSON), total (frames), precise_labels (JSON, ours)
    data/demo_<i>       attrs: num_samples, model_file (MJCF XML), attempt_index, scene_seed, demo_seed
        states          (T, 1 + nq + nv)   [time, qpos, qvel]
        actions         (T, 7)             absolute world-frame grip-site pose (pos, rotvec) + gripper
        rewards, dones  (T,)
        obs/<key>       low-dim observations incl. ground truth tool_pos_m, tool_quat_xyzw, tool_opening_m

The file is written as ``<output>.partial`` and renamed into place only when complete, so a
finished file is never half-written. The ``precise_labels`` attribute records how many
attempts were consumed; ``num_demos`` is the source of truth for which demo groups are
complete, so an interrupted ``.partial`` resumes without losing or duplicating episodes.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

PROGRESS_ATTR = "precise_labels"


@dataclass
class EpisodeRecord:
    attempt_index: int
    scene_seed: int
    demo_seed: int
    success: bool
    states: np.ndarray  # (T, 1 + nq + nv)
    actions: np.ndarray  # (T, 7) absolute world pose + gripper
    rewards: np.ndarray  # (T,)
    dones: np.ndarray  # (T,)
    obs: dict[str, np.ndarray] = field(default_factory=dict)
    # Compiled MJCF of this attempt's scene (hard resets re-sample object sizes, e.g. Lift's
    # cube), recorded for successful attempts only.
    model_xml: str = ""

    @property
    def num_samples(self) -> int:
        return int(self.actions.shape[0])


def partial_path(output: Path) -> Path:
    return output.with_name(output.name + ".partial")


def partial_exists(output: Path) -> bool:
    return partial_path(Path(output)).exists()


def read_progress(path: Path) -> tuple[dict, dict]:
    """(generation progress, env_args) of a finished ``generate`` file."""
    try:
        with h5py.File(path, "r") as f:
            if "data" not in f or PROGRESS_ATTR not in f["data"].attrs:
                raise ValueError(f"{path} is not a file written by `generate` (no data.attrs[{PROGRESS_ATTR!r}])")
            return json.loads(f["data"].attrs[PROGRESS_ATTR]), json.loads(f["data"].attrs["env_args"])
    except OSError as e:
        raise OSError(f"cannot read {path} (corrupt or not HDF5?): {e}") from e


class DemoFileWriter:
    """Appends successful episodes to a robomimic-layout file; see module docstring."""

    def __init__(self, output: Path, env_args: dict, generation: dict, resume: bool, first_attempt: int = 0):
        self.output = Path(output)
        self.partial = partial_path(self.output)
        self.output.parent.mkdir(parents=True, exist_ok=True)
        if resume and self.output.exists() and not self.partial.exists():
            os.replace(self.output, self.partial)  # extend a finished file
        if not resume and (self.output.exists() or self.partial.exists()):
            existing = self.output if self.output.exists() else self.partial
            raise FileExistsError(f"{existing} exists; pass --resume=true to continue it or choose another --output")
        fresh = not self.partial.exists()
        try:
            self.f = h5py.File(self.partial, "a")
        except OSError as e:
            raise OSError(f"cannot open {self.partial} to resume it (corrupt or truncated HDF5?): {e}") from e
        if fresh:
            data = self.f.create_group("data")
            data.attrs["env_args"] = json.dumps(env_args)
            data.attrs["total"] = 0
            self.progress = {**generation, "num_demos": 0, "next_attempt": first_attempt, "failed_attempts": 0}
            self._write_progress()
        else:
            self._load_for_resume(env_args, generation)

    def _load_for_resume(self, env_args: dict, generation: dict) -> None:
        if "data" not in self.f or PROGRESS_ATTR not in self.f["data"].attrs:
            raise ValueError(f"{self.partial} is not a file written by `generate`; cannot resume it")
        data = self.f["data"]
        self.progress = json.loads(data.attrs[PROGRESS_ATTR])
        stored_args = json.loads(data.attrs["env_args"])
        for key in ("task", "robot", "seed"):
            if self.progress.get(key) != generation.get(key):
                raise ValueError(
                    f"cannot resume {self.partial}: it was generated with {key}={self.progress.get(key)!r}, "
                    f"now {key}={generation.get(key)!r}"
                )
        if stored_args != json.loads(json.dumps(env_args)):
            raise ValueError(f"cannot resume {self.partial}: its env_args differ from this run's scene configuration")
        # Drop groups written after the last committed progress record (interrupted mid-episode).
        for name in list(data.keys()):
            if name.startswith("demo_") and int(name.split("_")[1]) >= self.progress["num_demos"]:
                del data[name]
        self.f.flush()

    @property
    def num_demos(self) -> int:
        return int(self.progress["num_demos"])

    @property
    def next_attempt(self) -> int:
        return int(self.progress["next_attempt"])

    def _write_progress(self) -> None:
        self.f["data"].attrs[PROGRESS_ATTR] = json.dumps(self.progress)
        self.f.flush()

    def record_attempt(self, episode: EpisodeRecord) -> None:
        """Store a successful episode (or count a failed one), then commit the progress."""
        if episode.attempt_index != self.next_attempt:
            raise RuntimeError(f"attempt {episode.attempt_index} out of order; expected {self.next_attempt}")
        if episode.success:
            g = self.f["data"].create_group(f"demo_{self.num_demos}")
            g.attrs["num_samples"] = episode.num_samples
            g.attrs["model_file"] = episode.model_xml
            g.attrs["attempt_index"] = episode.attempt_index
            g.attrs["scene_seed"] = episode.scene_seed
            g.attrs["demo_seed"] = episode.demo_seed
            for name in ("states", "actions", "rewards", "dones"):
                g.create_dataset(name, data=getattr(episode, name))
            g.create_dataset("actions_abs", data=episode.actions)
            for key, value in episode.obs.items():
                g.create_dataset(f"obs/{key}", data=value)
            self.f["data"].attrs["total"] = int(self.f["data"].attrs["total"]) + episode.num_samples
            self.progress["num_demos"] += 1
        else:
            self.progress["failed_attempts"] += 1
        self.progress["next_attempt"] += 1
        self._write_progress()

    def finish(self) -> Path:
        """Close and move the completed file into place."""
        self.f.close()
        os.replace(self.partial, self.output)
        return self.output

    def close(self) -> None:
        """Close without finishing (interrupted): the .partial stays for --resume."""
        if self.f.id.valid:
            self.f.close()


def demo_order(data: h5py.Group) -> list[str]:
    """The ``demo_*`` groups of a file's ``data`` group in numeric order (demo_2 before demo_10;
    names that are not numbered sort as text)."""
    names = [k for k in data.keys() if k.startswith("demo_")]
    try:
        return sorted(names, key=lambda k: int(k.split("_", 1)[1]))
    except ValueError:
        return sorted(names)


def demo_names(f: h5py.File) -> list[str]:
    """The file's demo groups in numeric order (see :func:`demo_order`)."""
    return demo_order(f["data"])
