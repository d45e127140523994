"""Reading demonstration files: our `generate` output, robomimic v1.5 and MimicGen files.

Everything is validated before anything is written, and every problem is reported as a
:class:`ConversionInputError` that names the file, the demo and the mismatch.

How a file maps to our scene
- ``env_name`` is looked up in the task registry (``TaskSpec.env_names``: ``Lift``,
  ``Stack``/``Stack_D0``, ``NutAssemblySquare``/``Square_D0``, and our ``Precise*``).
- The arm comes from ``env_kwargs["robots"]`` (``Panda`` or ``IIWA``).
- Files we wrote carry their own rig in ``env_kwargs``; other files get the default rig.
- The stored ``model_file`` is never loaded (1.4-era XML does not load in robosuite 1.5):
  states are set into our own scene, which requires ``states.shape[1] == 1 + nq + nv``.

Actions: absolute world-frame targets are used as they are (``actions_abs``, or ``actions``
when the file's controller was absolute). Delta actions (robomimic's default) cannot be
turned into absolute targets without re-running the controller, so the commanded target is
taken as the tool pose reached at t+1, with the file's gripper channel.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from lerobot_precise_labels.io.robomimic_hdf5 import demo_order
from lerobot_precise_labels.sim.factory import env_args as our_env_args
from lerobot_precise_labels.sim.rig import RigConfig, load_rig_file, rig_with_size
from lerobot_precise_labels.sim.robots import ROBOTS
from lerobot_precise_labels.sim.tasks import TaskSpec, available_tasks, get_task, task_for_source_env

OUR_ENV_PREFIX = "Precise"


class ConversionInputError(ValueError):
    """A demonstration file that cannot be converted; the message says where and why."""


@dataclass
class SourceDemo:
    name: str  # e.g. "demo_3"
    index: int  # position in the file's demo order
    num_samples: int
    action_kind: str  # "absolute" (env actions / actions_abs) or "next_pose" (derived)


@dataclass
class SourceFile:
    path: Path
    task: TaskSpec
    robot: str  # "iiwa" | "panda"
    scene_args: dict  # robomimic env_args of *our* scene to replay the states in
    source_env_name: str
    demos: list[SourceDemo]

    @property
    def rig(self) -> RigConfig:
        return RigConfig.from_dict(self.scene_args["env_kwargs"]["rig"])


def _robot_of(path: Path, env_kwargs: dict) -> str:
    robots = env_kwargs.get("robots", "Panda")
    robot = robots[0] if isinstance(robots, list | tuple) else robots
    for ours, robosuite_name in ROBOTS.items():
        if str(robot).lower() in (ours, robosuite_name.lower()):
            return ours
    raise ConversionInputError(f"{path}: robot {robot!r} is not supported; expected one of {sorted(ROBOTS.values())}")


def _is_absolute_controller(env_kwargs: dict) -> bool:
    cfg = env_kwargs.get("controller_configs") or {}
    arm = (cfg.get("body_parts") or {}).get("right", cfg)
    return arm.get("input_type") == "absolute" and arm.get("input_ref_frame", "base") == "world"


def open_source(path: Path, scene_state_dim: Callable[[dict], int] | None = None,
                reconstruction_size_px: int | None = None, rig_file: Path | None = None) -> SourceFile:
    """Open and validate a file in one pass.

    ``scene_state_dim(scene_args)`` returns 1 + nq + nv of the scene the demos will be replayed
    in; when given, every demo's state width is checked against it. Files without our rig are
    replayed with ``rig_file``'s rig (default: the built-in one), at ``reconstruction_size_px``
    if given; a file that carries its own rig keeps it, and a ``rig_file`` that differs from it
    is refused.
    """
    path = Path(path)
    if not path.is_file():
        raise ConversionInputError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ConversionInputError(f"{path}: not a readable HDF5 file (corrupt or truncated?): {e}") from e
    with f:
        if "data" not in f:
            raise ConversionInputError(f"{path}: no 'data' group; not a robomimic/MimicGen demonstration file")
        data = f["data"]
        if "env_args" not in data.attrs:
            raise ConversionInputError(f"{path}: 'data' has no 'env_args' attribute (robomimic layout expected)")
        try:
            env_args = json.loads(data.attrs["env_args"])
            env_name = env_args["env_name"]
            env_kwargs = env_args.get("env_kwargs", {})
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise ConversionInputError(f"{path}: 'env_args' is not valid robomimic JSON: {e}") from e
        task = task_for_source_env(env_name)
        if task is None:
            raise ConversionInputError(
                f"{path}: unknown env name {env_name!r}; supported tasks {available_tasks()} accept "
                + ", ".join(sorted(n for t in available_tasks() for n in get_task(t).env_names))
            )
        robot = _robot_of(path, env_kwargs)
        try:
            wanted = load_rig_file(rig_file) if rig_file is not None else None
        except ValueError as e:
            raise ConversionInputError(str(e)) from e
        if env_name.startswith(OUR_ENV_PREFIX) and "rig" in env_kwargs:
            try:
                own = RigConfig.from_dict(env_kwargs["rig"]).validate()
            except (KeyError, TypeError, ValueError) as e:
                raise ConversionInputError(f"{path}: env_args.env_kwargs.rig: {e}") from e
            if wanted is not None and own.to_dict() != wanted.to_dict():
                raise ConversionInputError(
                    f"{path} was recorded with its own camera rig, which differs from --rig={rig_file}: its depth "
                    "views exist only for the rig it was rendered with; leave --rig out for this file")
            scene_args = json.loads(json.dumps(env_args))
        else:
            try:
                rig = rig_with_size(wanted or RigConfig(), reconstruction_size_px, rig_file)
            except ValueError as e:
                raise ConversionInputError(f"{path}: {e}") from e
            scene_args = our_env_args(task.task_id, robot, rig=rig)
        state_dim = scene_state_dim(scene_args) if scene_state_dim is not None else None
        absolute = _is_absolute_controller(env_kwargs)
        names = demo_order(data)
        if not names:
            raise ConversionInputError(f"{path}: no demo_* groups in 'data'")
        demos = []
        for index, name in enumerate(names):
            demos.append(_validate_demo(path, data, name, index, state_dim, absolute))
    return SourceFile(path=path, task=task, robot=robot, scene_args=scene_args, source_env_name=env_name, demos=demos)


def _validate_demo(path: Path, data: h5py.Group, name: str, index: int, state_dim: int | None,
                   absolute: bool) -> SourceDemo:
    where = f"{path}: {name}"
    g = data[name]
    if "states" not in g:
        raise ConversionInputError(f"{where}: missing 'states' (needed to replay the demo in our scene)")
    try:
        states = g["states"][()]
    except OSError as e:
        raise ConversionInputError(f"{where}: cannot read 'states' (truncated file?): {e}") from e
    if states.ndim != 2 or states.shape[0] == 0:
        raise ConversionInputError(f"{where}: empty demo (states shape {states.shape})")
    if state_dim is not None and states.shape[1] != state_dim:
        raise ConversionInputError(
            f"{where}: states have {states.shape[1]} columns, our scene expects 1 + nq + nv = {state_dim} "
            f"(different task, robot or gripper?)"
        )
    bad = np.argwhere(~np.isfinite(states))
    if len(bad):
        raise ConversionInputError(f"{where}: non-finite state at frame {int(bad[0, 0])}, column {int(bad[0, 1])}")
    n = states.shape[0]
    if "num_samples" in g.attrs and int(g.attrs["num_samples"]) != n:
        raise ConversionInputError(f"{where}: num_samples={int(g.attrs['num_samples'])} but states has {n} rows")
    action_name = "actions_abs" if "actions_abs" in g else "actions"
    if action_name not in g:
        raise ConversionInputError(f"{where}: missing 'actions'")
    try:
        actions = g[action_name][()]
    except OSError as e:
        raise ConversionInputError(f"{where}: cannot read '{action_name}' (truncated file?): {e}") from e
    if actions.shape[0] != n or actions.ndim != 2 or actions.shape[1] < 7:
        raise ConversionInputError(f"{where}: '{action_name}' has shape {actions.shape}, expected ({n}, 7)")
    if not np.isfinite(actions).all():
        raise ConversionInputError(f"{where}: non-finite values in '{action_name}'")
    kind = "absolute" if (action_name == "actions_abs" or absolute) else "next_pose"
    return SourceDemo(name=name, index=index, num_samples=n, action_kind=kind)


def load_demo(path: Path, demo: SourceDemo) -> tuple[np.ndarray, np.ndarray, str]:
    """(states, actions, model_file XML) of one demo; actions are the absolute ones if present."""
    with h5py.File(path, "r") as f:
        g = f["data"][demo.name]
        actions = g["actions_abs"][()] if "actions_abs" in g else g["actions"][()]
        model_xml = g.attrs.get("model_file", "")
        if isinstance(model_xml, bytes):
            model_xml = model_xml.decode()
        return g["states"][()], actions[:, :7], str(model_xml)
