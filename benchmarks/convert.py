"""Conversion throughput on this machine, as JSON: frames per second with 1 and 2 worker
processes (median over repeats, and the 2-worker / 1-worker ratio measured in the same run),
and the bytes per frame of every stream, for lossless and lossy depth.

    uv run python benchmarks/convert.py [--episodes=2] [--size_px=256] [--repeats=1]

A `generate` file (Lift on iiwa) is made first in a temporary folder; conversion renders every
camera once per frame (4 reconstruction RGB-D + agentview + wrist) and encodes 10 videos.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from flags import parse


@dataclass
class ConvertBenchConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    episodes: int = 2  # Lift iiwa demonstrations generated and converted
    size_px: int = 256  # reconstruction camera size
    repeats: int = 1  # timed conversions per worker count (the median is reported)


def main() -> None:
    from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
    from lerobot_precise_labels.sim.generate import GenerateConfig, generate

    a = parse(ConvertBenchConfig)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = tmp / "lift_iiwa.hdf5"
        generate(GenerateConfig(task="lift", robot="iiwa", episodes=a.episodes, seed=0, output=src, workers=2,
                                reconstruction_size_px=a.size_px), show_progress=False)
        fps, sizes, frames = {}, {}, 0
        for workers in (1, 2):
            runs = []
            for r in range(a.repeats):
                out = tmp / f"w{workers}_r{r}"
                t0 = time.perf_counter()
                summary = convert(ConvertConfig(input=src, output_root=out, repo_id="bench/lift", workers=workers),
                                  show_progress=False)
                runs.append(summary["frames"] / (time.perf_counter() - t0))
                frames = summary["frames"]
                sizes["lossless"] = summary["bytes_per_frame"]
            fps[workers] = statistics.median(runs)
        lossy = convert(ConvertConfig(input=src, output_root=tmp / "lossy", repo_id="bench/lossy", workers=2,
                                      depth_codec="lossy"), show_progress=False)
        sizes["lossy_depth"] = {k: v for k, v in lossy["bytes_per_frame"].items() if ".depth." in k}
    print(json.dumps({
        "benchmark": "convert", "episodes": a.episodes, "frames": frames, "reconstruction_size_px": a.size_px,
        "repeats": a.repeats, "frames_per_s_1_worker": round(fps[1], 2), "frames_per_s_2_workers": round(fps[2], 2),
        "speedup_2_vs_1_workers": round(fps[2] / fps[1], 2), "bytes_per_frame": sizes,
    }, indent=1))


if __name__ == "__main__":
    main()
