"""Data-loading cost of a low-dim training batch, LeRobot's query against compat's column cache.

    uv run python benchmarks/training_data.py [--episodes=5] [--batches=20] [--batch_size=64]

A Lift TD dataset is generated, converted (policy views only) and mixed low-dim (``mix
--images=false``, what ``benchmarks/policy_lowdim.py`` trains on) in a temporary folder; then
batches with the diffusion policy's ``delta_timestamps`` (2 observation steps, 16 actions) are
read through ``LeRobotDataset.__getitem__``, alternating LeRobot 0.6.1's own
``_query_hf_dataset`` and :mod:`lerobot_precise_labels.compat.lerobot_column_query`.
Prints JSON: median seconds per batch for each and their ratio (same run, same samples).
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flags import parse


@dataclass
class TrainingDataConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    episodes: int = 5  # Lift Panda demonstrations
    batches: int = 20  # timed batches
    batch_size: int = 64  # samples per batch


def main() -> None:
    a = parse(TrainingDataConfig)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_precise_labels.compat import lerobot_column_query as fix
    from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
    from lerobot_precise_labels.mixing.mix import MixConfig, mix
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    fps = 20
    dt = {"observation.state": [-1 / fps, 0], "observation.environment_state": [-1 / fps, 0],
          "action": [i / fps for i in range(-1, 15)]}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        generate(GenerateConfig(task="lift", robot="panda", episodes=a.episodes, seed=0, output=tmp / "td.hdf5",
                                workers=2), show_progress=False)
        convert(ConvertConfig(input=tmp / "td.hdf5", output_root=tmp / "td", repo_id="bench/td", role="td",
                              reconstruction_views=False, workers=2), show_progress=False)
        mix(MixConfig(td_root=tmp / "td", td_episodes=a.episodes, hd_root=None, hd_episodes=0, seed=0,
                      output_root=tmp / "mix", repo_id="bench/mix", images=False), show_progress=False)
        rng = np.random.default_rng(0)
        seconds = {"lerobot": [], "compat": []}
        datasets = {}
        for name, patch in (("lerobot", fix.uninstall), ("compat", fix.install)):
            patch()
            datasets[name] = LeRobotDataset("bench/mix", root=tmp / "mix", delta_timestamps=dt)
            datasets[name][0]  # the column cache is built on first use, outside the timing
        n = len(datasets["lerobot"])
        for _ in range(a.batches):
            idx = rng.integers(0, n, a.batch_size)
            for name, patch in (("lerobot", fix.uninstall), ("compat", fix.install)):
                patch()
                t0 = time.perf_counter()
                for i in idx:
                    datasets[name][int(i)]
                seconds[name].append(time.perf_counter() - t0)
        fix.install()
    med = {k: float(np.median(v)) for k, v in seconds.items()}
    print(json.dumps({"benchmark": "training_data", "frames": n, "batch_size": a.batch_size, "batches": a.batches,
                      "median_s_per_batch": {k: round(v, 4) for k, v in med.items()},
                      "ratio_compat_over_lerobot": round(med["compat"] / med["lerobot"], 4)}, indent=1))


if __name__ == "__main__":
    main()
