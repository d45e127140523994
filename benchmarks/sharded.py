"""Sharded conversion and labelling throughput, 1 vs 2 local datatrove workers, as JSON.

    uv run python benchmarks/sharded.py [--episodes=4] [--frames=40] [--size_px=128] [--repeats=1]

A `generate` file (Lift on iiwa) is made in a temporary folder and its demos cut to
``--frames`` frames (the converter replays stored states, so a cut demo is a valid demo). The
same file is converted, and the first conversion labelled, with the default executor
(datatrove's LocalPipelineExecutor, one task per episode) and ``--workers`` 1 and 2. Frames per
second cover the whole command: planning, the shards, and the aggregation or the writing of
the labelled dataset. Medians over ``--repeats``; the 2-worker / 1-worker ratios are measured
in the same run. The load average is printed too: on a shared machine it bounds the speed-up.
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from flags import parse


def cut_demos(src: Path, dst: Path, frames: int) -> Path:
    """A copy of a robomimic file with every demo cut to its first ``frames`` frames."""
    import h5py

    with h5py.File(src, "r") as fi, h5py.File(dst, "w") as fo:
        data = fo.create_group("data")
        data.attrs.update(dict(fi["data"].attrs))
        total = 0
        for name, gi in fi["data"].items():
            if not name.startswith("demo_"):
                continue
            go = data.create_group(name)
            n = min(frames, gi["states"].shape[0])
            for key in ("states", "actions", "actions_abs", "rewards", "dones"):
                if key in gi:
                    go.create_dataset(key, data=gi[key][:n])
            go.attrs.update(dict(gi.attrs))
            go.attrs["num_samples"] = n
            total += n
        data.attrs["total"] = total
    return dst


@dataclass
class ShardedConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    episodes: int = 4  # Lift iiwa demonstrations
    frames: int = 40  # frames kept per demo
    size_px: int = 128  # reconstruction camera size
    repeats: int = 1  # timed runs per worker count (the median is reported)


def main() -> None:
    from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    a = parse(ShardedConfig)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        full = tmp / "lift_iiwa_full.hdf5"
        generate(GenerateConfig(task="lift", robot="iiwa", episodes=a.episodes, seed=0, output=full, workers=2,
                                reconstruction_size_px=a.size_px), show_progress=False)
        src = cut_demos(full, tmp / "lift_iiwa.hdf5", a.frames)
        runs: dict[str, dict[int, list[float]]] = {"convert": {1: [], 2: []}, "label": {1: [], 2: []}}
        frames = 0
        for r in range(a.repeats):
            for workers in (1, 2):
                out = tmp / f"convert_w{workers}_r{r}"
                t0 = time.perf_counter()
                summary = convert(ConvertConfig(input=src, output_root=out, repo_id="bench/lift", role="hd",
                                                workers=workers), show_progress=False)
                runs["convert"][workers].append(summary["frames"] / (time.perf_counter() - t0))
                frames = summary["frames"]
            for workers in (1, 2):
                t0 = time.perf_counter()
                summary = label_dataset(LabelConfig(input_root=tmp / f"convert_w1_r{r}",
                                                    output_root=tmp / f"label_w{workers}_r{r}", workers=workers),
                                        show_progress=False)
                runs["label"][workers].append(summary["frames"] / (time.perf_counter() - t0))
    result = {"benchmark": "sharded", "executor": "datatrove LocalPipelineExecutor, one task per episode",
              "episodes": a.episodes, "frames": frames, "reconstruction_size_px": a.size_px, "repeats": a.repeats,
              "cpu_count": os.cpu_count(), "load_average_1min": {"before": round(load_before[0], 2),
                                                                 "after": round(os.getloadavg()[0], 2)}}
    for stage, by_workers in runs.items():
        fps = {w: statistics.median(v) for w, v in by_workers.items()}
        result[stage] = {"frames_per_s_1_worker": round(fps[1], 2), "frames_per_s_2_workers": round(fps[2], 2),
                         "ratio_2_vs_1_workers": round(fps[2] / fps[1], 2),
                         "runs_frames_per_s": {str(w): [round(x, 2) for x in v] for w, v in by_workers.items()}}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
