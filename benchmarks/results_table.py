"""The README's results table: TD alone, HD alone and a few TD + more HD, per task, from the dated reports.

    python benchmarks/results_table.py [--write_readme=true] [--results_dir=docs/results] [--readme=README.md]

Per task, the row comes from the newest ``docs/results/<date>-paper_table[-k].json`` whose task
has a held-out block (``benchmarks/paper_table.py`` writes them: per row the held-out block's
successes and rollouts, ``td_episodes`` and ``hd_episodes``). Lift and square were measured
before those JSON reports existed (``benchmarks/policy_lowdim.py``, reported in markdown): their
figures are declared in ``DECLARED`` below, each with the report that holds it, and a
paper_table JSON that holds the task replaces them. Prints the table as markdown, with Wilson
95% intervals; ``--write_readme=true`` also puts it between the ``<!-- results:begin -->`` and
``<!-- results:end -->`` lines of the README. Reads and writes text only: no simulator, no torch.
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from flags import parse
from intervals import wilson

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
COLUMNS = (("td", "TD alone"), ("hd", "HD alone"), ("mix", "few TD + more HD"))
# Results that predate the paper_table JSON reports: (task, column, training set, successes,
# held-out scenes, report). The held-out blocks were fixed before they ran: lift seeds 1150-1549,
# square seeds 1050-1149; HD labelled with the default rule (controller_inverse) from estimated poses.
DECLARED = (
    ("lift", "td", "50 TD", 398, 400, "2026-12-18-policy_lift.md"),
    ("lift", "hd", "50 HD", 397, 400, "2026-12-18-policy_lift.md"),
    ("lift", "mix", "5 TD + 50 HD", 397, 400, "2026-12-18-policy_lift.md"),
    ("square", "td", "50 TD", 87, 100, "2026-12-20-policy_square.md"),
    ("square", "hd", "50 HD", 89, 100, "2026-12-20-policy_square.md"),
    ("square", "mix", "10 TD + 50 HD", 89, 100, "2026-12-20-policy_square.md"),
)


@dataclass
class ResultsTableConfig:
    """Flags of this script (``--help`` lists them)."""

    write_readme: bool = False  # also replace the README's block between the results markers
    results_dir: Path = ROOT / "docs" / "results"  # the dated reports
    readme: Path = ROOT / "README.md"
    decimals: int = 3  # digits of the bounds of the Wilson interval


def _report_key(path: Path) -> tuple[str, int]:
    """Newest first by date, then by the suffix a second report of one day gets (-2, -3, ...)."""
    m = re.match(r"(\d{4}-\d{2}-\d{2})-paper_table(?:-(\d+))?\.json$", path.name)
    return (m.group(1), int(m.group(2) or 1)) if m else ("", 0)


def _cell(label: str, successes: int | None, trials: int | None, decimals: int) -> str:
    if successes is None or not trials:
        return f"{label}: not run yet"
    low, high = wilson(successes, trials)
    return f"{label}: {successes}/{trials} [{low:.{decimals}f}, {high:.{decimals}f}]"


def paper_table_rows(results_dir: Path, decimals: int) -> dict[str, tuple[list[str], Path]]:
    """Per task, its cells from the newest paper_table JSON in which it has a held-out block."""
    out: dict[str, tuple[list[str], Path]] = {}
    for path in sorted(results_dir.glob("*-paper_table*.json"), key=_report_key, reverse=True):
        if not _report_key(path)[0]:
            continue
        for task in json.loads(path.read_text())["tasks"]:
            rows = task["rows"]
            if task["task"] in out or not any((rows.get(c) or {}).get("heldout") for c, _ in COLUMNS):
                continue
            sizes = {"td": (task["n"], 0), "hd": (0, task["n"]), "mix": (task["td_quarter"], task["mix_hd"])}
            cells = []
            for column, _ in COLUMNS:
                row = rows.get(column) or {}
                td, hd = (row["td_episodes"], row["hd_episodes"]) if row else sizes[column]
                label = " + ".join(f"{n} {kind}" for n, kind in ((td, "TD"), (hd, "HD")) if n)
                held = row.get("heldout") or {}
                cells.append(_cell(label, held.get("successes"), held.get("rollouts"), decimals))
            out[task["task"]] = (cells, path.with_suffix(".md"))
    return out


def table(a: ResultsTableConfig) -> str:
    rows: dict[str, tuple[list[str], Path]] = {}
    for task, column, label, successes, trials, report in DECLARED:
        cells, _ = rows.setdefault(task, ([""] * len(COLUMNS), a.results_dir / report))
        cells[[c for c, _ in COLUMNS].index(column)] = _cell(label, successes, trials, a.decimals)
    rows.update(paper_table_rows(a.results_dir, a.decimals))
    lines = ["| task | " + " | ".join(name for _, name in COLUMNS) + " | report |", "|---|---|---|---|---|"]
    for task, (cells, report) in rows.items():
        link = Path(os.path.relpath(report, a.readme.parent)).as_posix()
        lines.append(f"| {task} | " + " | ".join(cells) + f" | [{report.stem}]({link}) |")
    lines += ["", "Successes on held-out Panda scenes fixed in advance, Wilson 95% in brackets; low-dim diffusion "
              "policies; HD labelled with the default action rule from estimated poses. Written by "
              "`python benchmarks/results_table.py --write_readme=true`: edit the reports, not this block."]
    return "\n".join(lines)


def write_readme(readme: Path, block: str) -> None:
    text = readme.read_text()
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        sys.exit(f"results_table.py: error: {readme} needs one {BEGIN} line followed by one {END} line")
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    readme.write_text(f"{head}{BEGIN}\n{block}\n{END}{tail}")


def main() -> None:
    a = parse(ResultsTableConfig, quiet=False)  # nothing here prints library chatter to quiet
    block = table(a)
    print(block)
    if a.write_readme:
        write_readme(a.readme, block)


if __name__ == "__main__":
    main()
