"""Reading a dataset to label: opened and checked (files, environment state, sidecar), an
episode's rows, and the views as a simulated rig would see them (benchmarks and tests only)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Protocol

from lerobot_precise_labels.contract import DatasetLayoutError, check_environment_state, read_sidecar
from lerobot_precise_labels.labelling.episode import LabellingError


class SimulatedRig(Protocol):
    """What a simulated rig does to clean rendered views (sim/rig_model.py's ``RigModelConfig``):
    benchmarks and tests label simulated episodes as a real rig would see them by passing one to
    :func:`label_dataset`. A real recording needs none, so `label`'s flags do not carry it."""

    enabled: bool

    def degrader(self, stream: int) -> Callable[[list], list]: ...

    def to_record(self) -> dict: ...


def seen_through(frames: Iterable[list], sensor: SimulatedRig | None, stream: int) -> Iterator[list]:
    """An episode's views as the simulated rig ``sensor`` sees them (as they are without one)."""
    if sensor is None or not sensor.enabled:
        yield from frames
        return
    degrade = sensor.degrader(stream)
    for views in frames:
        yield degrade(views)


def open_dataset(root: Path):
    """The dataset at ``root`` as LeRobot reads it, and its sidecar, once its files are checked
    (before LeRobot is imported: a refusal comes in seconds)."""
    from lerobot_precise_labels.io.local_dataset import DatasetFilesError, check_local_dataset

    try:
        info = check_local_dataset(root)  # missing or damaged files named here, never fetched from the Hub
    except DatasetFilesError as e:
        raise LabellingError(str(e)) from None
    try:
        check_environment_state(info.get("features", {}), root)
    except DatasetLayoutError as e:
        raise LabellingError(str(e)) from e
    sidecar = read_sidecar(root)
    repo_id = sidecar.repo_id or f"local/{root.name}"
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo_id, root=root, depth_output_unit="m"), sidecar


def episode_rows(dataset, episode: int) -> range:
    ep = dataset.meta.episodes[episode]
    return range(int(ep["dataset_from_index"]), int(ep["dataset_to_index"]))
