"""Shared fixtures: real robosuite scenes, built once per test session and reused."""

from __future__ import annotations

import numpy as np
import pytest

import lerobot_precise_labels  # noqa: F401  (registers the Precise* environments)
from lerobot_precise_labels.sim.factory import make_env

TASKS = ("lift", "stack", "square")
ROBOTS = ("iiwa", "panda")

_ENVS: dict = {}


def scene(task: str, robot: str):
    """A rendering-enabled env for (task, robot), reset to a fixed seed."""
    key = (task, robot)
    if key not in _ENVS:
        _ENVS[key] = make_env(task, robot, render=True)
    env = _ENVS[key]
    env.rng.bit_generator.state = np.random.default_rng(7).bit_generator.state
    env.reset()
    return env


@pytest.fixture(scope="session", autouse=True)
def _close_envs():
    yield
    for env in _ENVS.values():
        env.close()
