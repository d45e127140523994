"""Test helper: shortened copies of generated demonstration files (fast, still valid demos)."""

from __future__ import annotations

import json

import h5py

FRAMES = 24


def shorten_demo_file(src, dst, frames=FRAMES, demos=None, env_name=None, env_version=None, env_kwargs_update=None,
                      drop_actions_abs=False, add_actions_abs=False):
    """Copy a generated file keeping the first `frames` rows of each demo (optionally re-labelled)."""
    with h5py.File(src, "r") as fi, h5py.File(dst, "w") as fo:
        data = fo.create_group("data")
        env_args = json.loads(fi["data"].attrs["env_args"])
        if env_name:
            env_args["env_name"] = env_name
        if env_version:
            env_args["env_version"] = env_version
        env_args["env_kwargs"].update(env_kwargs_update or {})
        data.attrs["env_args"] = json.dumps(env_args)
        names = sorted(k for k in fi["data"] if k.startswith("demo_"))[: demos]
        total = 0
        for name in names:
            gi, go = fi["data"][name], data.create_group(name)
            for key in ("states", "actions", "rewards", "dones"):
                go.create_dataset(key, data=gi[key][:frames])
            if add_actions_abs:
                go.create_dataset("actions_abs", data=gi["actions"][:frames])
            for key in gi["obs"]:
                go.create_dataset(f"obs/{key}", data=gi["obs"][key][:frames])
            for key, value in gi.attrs.items():
                go.attrs[key] = value
            go.attrs["num_samples"] = min(frames, gi["states"].shape[0])
            total += go.attrs["num_samples"]
        data.attrs["total"] = total
    return dst


def generate_and_rebuild(task: str, out, robot: str = "panda", seed: int = 5):
    """Generate one scripted demo, then rebuild its scene from the file's own env_args alone.

    Returns (env_name, env, states): ``env`` is the rebuilt robosuite env (close it), ``states``
    the demo's stored simulator states, ready to be set and judged by the caller.
    """
    import robosuite

    from lerobot_precise_labels.io.robomimic_hdf5 import demo_names
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    generate(GenerateConfig(task=task, robot=robot, episodes=1, seed=seed, output=out), show_progress=False)
    with h5py.File(out, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        states = f["data"][demo_names(f)[0]]["states"][()]
    env = robosuite.make(env_args["env_name"], **{**env_args["env_kwargs"], "has_offscreen_renderer": False})
    env.reset()
    return env_args["env_name"], env, states


def solved_at(env, state) -> bool:
    env.sim.set_state_from_flattened(state)
    env.sim.forward()
    return bool(env._check_success())
