"""How long each subcommand's ``--help`` takes, and how long it takes to refuse a bad input, as a
user runs it (a new process each time).

    uv run python benchmarks/cli_startup.py [--runs=5] [--commands=label,mix]

Prints JSON: per subcommand the median, min and max wall seconds over ``--runs`` runs of
``lerobot-precise-labels <subcommand> --help`` and of the subcommand given an input that does
not exist (``REFUSALS``: it must exit non-zero), and beside them the bare interpreter's start-up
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

# per subcommand, flags naming an input that does not exist: refused before the heavy libraries
REFUSALS = {
    "generate": ["--task=no_such_task", "--output=/nonexistent/x.hdf5"],
    "convert": ["--input=/nonexistent/x.hdf5", "--output_root=/nonexistent/out"],
    "label": ["--input_root=/nonexistent/in", "--output_root=/nonexistent/out"],
    "mix": ["--td_root=/nonexistent/td", "--td_episodes=1", "--output_root=/nonexistent/out"],
    "eval-labels": ["--root=/nonexistent/in"],
    "fit-action-model": ["--td_root=/nonexistent/td", "--output=/nonexistent/m.json"],
    "push": ["--root=/nonexistent/in", "--repo_id=user/x"],
    "calibrate": ["--root=/nonexistent/in", "--calibration=/nonexistent/rig.yaml"],
    "check-robot": ["--root=/nonexistent/in"],
}


@dataclass
class CliStartupConfig:
    """Flags of this benchmark (``--help`` lists them)."""

    runs: int = 5
    commands: str = ""  # comma-separated subcommands; empty: every subcommand


def _seconds(cmd: list[str], refused: bool = False) -> float:
    t0 = time.perf_counter()
    rc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    if (rc != 0) != refused:
        raise SystemExit(f"{' '.join(cmd)}: exit status {rc}, expected {'non-zero' if refused else '0'}")
    return time.perf_counter() - t0


def _rows(times: dict[str, list[float]]) -> dict:
    return {n: {"median_s": round(statistics.median(t), 3), "min_s": round(min(t), 3), "max_s": round(max(t), 3)}
            for n, t in times.items()}


def main() -> None:
    a = parse(CliStartupConfig)
    from lerobot_precise_labels.cli import SUBCOMMANDS

    names = [c for c in a.commands.split(",") if c] or list(SUBCOMMANDS)
    # the command of this interpreter's environment (a venv run without activating it included)
    beside = Path(sys.executable).with_name("lerobot-precise-labels")
    exe = str(beside) if beside.exists() else shutil.which("lerobot-precise-labels") or "lerobot-precise-labels"
    times: dict[str, list[float]] = {n: [] for n in ["python -c pass", *names]}
    refusing = [n for n in names if n in REFUSALS]
    refusals: dict[str, list[float]] = {n: [] for n in refusing}
    for _ in range(a.runs):  # interleaved: every command sees the same load of the machine
        times["python -c pass"].append(_seconds([sys.executable, "-c", "pass"]))
        for n in names:
            times[n].append(_seconds([exe, n, "--help"]))
        for n in refusing:
            refusals[n].append(_seconds([exe, n, *REFUSALS[n]], refused=True))
    rows, refused = _rows(times), _rows(refusals)
    slowest = max(names, key=lambda n: rows[n]["median_s"])
    print(json.dumps({"benchmark": "cli_startup", "runs": a.runs, "target_s": 2.0, "slowest": slowest,
                      "all_under_target": all(rows[n]["median_s"] < 2.0 for n in names), "help": rows,
                      "refusal_target_s": 5.0, "refusals_under_target": all(r["median_s"] < 5.0 for r in refused.values()),
                      "refusal": refused}, indent=1))


if __name__ == "__main__":
    main()
