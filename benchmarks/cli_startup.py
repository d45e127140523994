"""How long each subcommand's ``--help`` takes, as a user runs it (a new process each time).

    uv run python benchmarks/cli_startup.py [--runs=5] [--commands=label,mix]

Prints JSON: per subcommand the median, min and max wall seconds over ``--runs`` runs of
``lerobot-precise-labels <subcommand> --help``, and beside them the bare interpreter's start-up
(``python -c pass``) measured in the same loop, so a loaded machine shows in both.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from flags import parse


@dataclass
class CliStartupConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    runs: int = 5
    commands: str = ""  # comma-separated subcommands; empty: every subcommand


def _seconds(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    a = parse(CliStartupConfig)
    from lerobot_precise_labels.cli import SUBCOMMANDS

    names = [c for c in a.commands.split(",") if c] or list(SUBCOMMANDS)
    # the command of this interpreter's environment (a venv run without activating it included)
    beside = Path(sys.executable).with_name("lerobot-precise-labels")
    exe = str(beside) if beside.exists() else shutil.which("lerobot-precise-labels") or "lerobot-precise-labels"
    times: dict[str, list[float]] = {n: [] for n in ["python -c pass", *names]}
    for _ in range(a.runs):  # interleaved: every command sees the same load of the machine
        times["python -c pass"].append(_seconds([sys.executable, "-c", "pass"]))
        for n in names:
            times[n].append(_seconds([exe, n, "--help"]))
    rows = {n: {"median_s": round(statistics.median(t), 3), "min_s": round(min(t), 3), "max_s": round(max(t), 3)}
            for n, t in times.items()}
    slowest = max(names, key=lambda n: rows[n]["median_s"])
    print(json.dumps({"benchmark": "cli_startup", "runs": a.runs, "target_s": 2.0, "slowest": slowest,
                      "all_under_target": all(rows[n]["median_s"] < 2.0 for n in names), "help": rows}, indent=1))


if __name__ == "__main__":
    main()
