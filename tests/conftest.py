"""Shared fixtures: real robosuite scenes, built once per test session and reused."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import lerobot_precise_labels.sim.tasks  # noqa: F401  (registers the Precise* environments)
from lerobot_precise_labels.sim.factory import make_env

TASKS = ("lift", "stack", "square")
ROBOTS = ("iiwa", "panda")

_ENVS: dict = {}

# -- markers: unit (the default), sim (builds robosuite scenes or datasets from them), cli (runs a
# command in a new process: each pays the libraries' import), e2e (runs lerobot-train /
# lerobot-eval). `make test-fast` runs the unit tests; `make test` runs all. A test is sim (or
# cli) when its own code or any fixture it uses calls one of these; e2e is explicit.
SIM_CALLS = ("generate(", "scene(", "make_env(", "RobosuitePreciseEnv(", "convert(", "check_scripted_episode",
             "check_scene_builds", "label_dataset(", "generate_and_rebuild(", "rollout_env(", "run_colour_check(")
CLI_CALLS = ("subprocess.", "sys.executable", "_bench(", "Popen(")


def _calls(func, calls: tuple[str, ...], depth: int = 2) -> bool:
    """Whether ``func``'s source, or that of a helper of its own test module it calls (to
    ``depth`` levels), holds one of ``calls``."""
    import inspect

    try:
        source = inspect.getsource(func)
    except (OSError, TypeError):
        return False
    if any(call in source for call in calls):
        return True
    code, module = getattr(func, "__code__", None), getattr(func, "__module__", None)
    if depth == 0 or code is None:
        return False
    helpers = (func.__globals__.get(name) for name in code.co_names)
    return any(_calls(h, calls, depth - 1) for h in helpers
               if inspect.isfunction(h) and h.__module__ == module and h is not func)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("e2e") or item.get_closest_marker("sim") or item.get_closest_marker("cli"):
            continue
        fixtures = getattr(item, "_fixtureinfo", None)
        funcs = [getattr(item, "function", None)] + [
            d.func for name in (fixtures.names_closure if fixtures else ()) for d in fixtures.name2fixturedefs.get(name, ())]
        if any(_calls(f, SIM_CALLS) for f in funcs):
            item.add_marker(pytest.mark.sim)
        elif any(_calls(f, CLI_CALLS) for f in funcs):
            item.add_marker(pytest.mark.cli)
        else:
            item.add_marker(pytest.mark.unit)
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def load_benchmark(path: Path):
    """A script of benchmarks/ as a module (``bench_<stem>``), with its sibling helpers
    (``flags``, ``intervals``) importable while it loads."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        spec = importlib.util.spec_from_file_location(f"bench_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses resolves the string annotations through it
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARKS))
    return module


def scene(task: str, robot: str):
    """A rendering-enabled env for (task, robot), reset to a fixed seed."""
    key = (task, robot)
    if key not in _ENVS:
        _ENVS[key] = make_env(task, robot, render=True)
    env = _ENVS[key]
    env.rng.bit_generator.state = np.random.default_rng(7).bit_generator.state
    env.reset()
    return env


def check_scene_builds(env, class_name: str) -> None:
    """What every task's scene must have on both arms: its class, the rig's reconstruction cameras
    and the policy cameras, the tool's painted geoms in the tool colour, and no success at reset."""
    from lerobot_precise_labels.tool_colour import DEFAULT_TOOL_RGBA

    model = env.sim.model
    assert type(env).__name__ == class_name
    for cam in [*env.rig.reconstruction_camera_names, "agentview", "wrist"]:
        assert model.camera_name2id(cam) >= 0
    painted = [model.geom_name2id(n) for n in env.painted_geom_names]
    np.testing.assert_allclose(model.geom_rgba[painted], np.tile(DEFAULT_TOOL_RGBA, (3, 1)))  # the three painted gripper geoms
    assert not env._check_success()


def check_scripted_episode_succeeds(task: str, robot: str) -> None:
    """The scripted demonstrator solves the task's first seeded scene within the task's horizon,
    and the success was not there at the episode's first state."""
    from lerobot_precise_labels.sim.episode import run_attempt
    from lerobot_precise_labels.sim.tasks import get_task

    env = make_env(task, robot, render=False)
    record = run_attempt(env, task, 0, 0)
    assert record.success
    assert record.num_samples <= get_task(task).horizon_steps
    env.sim.set_state_from_flattened(record.states[0])
    env.sim.forward()
    assert not env._check_success()
    env.close()


@pytest.fixture(scope="session", autouse=True)
def _close_envs():
    yield
    for env in _ENVS.values():
        env.close()


@pytest.fixture(scope="session")
def lift_td_hd(tmp_path_factory):
    """Small real Lift sources for mixing and training: 3 TD (Panda) and 3 HD (iiwa) episodes of
    30 frames, converted at 128 px; the HD dataset also labelled. Built once per session."""
    from _demo_files import shorten_demo_file

    from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    d = tmp_path_factory.mktemp("lift_td_hd")
    roots = {}
    for robot, role in (("panda", "td"), ("iiwa", "hd")):
        full = d / f"lift_{robot}_full.hdf5"
        generate(GenerateConfig(task="lift", robot=robot, episodes=3, seed=21, output=full, workers=2,
                                reconstruction_size_px=128), show_progress=False)
        short = shorten_demo_file(full, d / f"lift_{robot}.hdf5", frames=30)
        roots[role] = d / role
        convert(ConvertConfig(input=short, output_root=roots[role], repo_id=f"local/lift_{role}", role=role,
                              workers=2), show_progress=False)
    roots["hd_labelled"] = d / "hd_labelled"
    label_dataset(LabelConfig(input_root=roots["hd"], output_root=roots["hd_labelled"], workers=2),
                  show_progress=False)
    return roots
