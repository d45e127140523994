"""The documentation stays readable and connected: guides are short, every relative link and
anchor resolves, and the README's results table is the one benchmarks/results_table.py writes.
Pure Python, no simulator."""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GUIDES = sorted((ROOT / "docs").glob("*.md"))  # docs/results/ and docs/predeclared/ are reports, not guides
MARKDOWN = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.M | re.S)


def _prose(text: str) -> str:
    """The text outside fenced code blocks and inline code (links there are not links)."""
    return re.sub(r"`[^`\n]*`", "", FENCE.sub("", text))


def _anchors(path: Path) -> Iterator[str]:
    """GitHub's heading ids: lower case, punctuation dropped, spaces to hyphens, repeats numbered."""
    seen: dict[str, int] = {}
    for line in FENCE.sub("", path.read_text()).splitlines():
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", m.group(1))
        slug = re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")
        seen[slug] = seen.get(slug, -1) + 1
        yield slug if seen[slug] == 0 else f"{slug}-{seen[slug]}"


def test_guides_and_readme_are_short():
    assert len(GUIDES) >= 10
    long = {p.name: n for p in GUIDES if (n := len(p.read_text().splitlines())) > 250}
    assert not long, f"guides over 250 lines (move the history into docs/results/): {long}"
    assert len((ROOT / "README.md").read_text().splitlines()) <= 150


@pytest.mark.parametrize("doc", MARKDOWN, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_at_existing_files_and_headings(doc):
    broken = []
    for target in LINK.findall(_prose(doc.read_text())):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (doc.parent / path).resolve() if path else doc
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in set(_anchors(dest)):
            broken.append(f"{target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    assert not broken, f"{doc.relative_to(ROOT)}: " + "; ".join(broken)


def test_anchor_ids_follow_github():
    page = ROOT / "docs" / "actions.md"
    ids = set(_anchors(page))
    assert "the-rules---labelleractiontype" in ids  # "## The rules: `--labeller.action.type=...`"
    assert "fit-action-model-a-controller-you-cannot-write-down" in ids  # "### `fit-action-model`: a controller ..."


def test_readme_results_block_is_what_the_script_writes():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "results_table.py")], capture_output=True,
                         text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    readme = (ROOT / "README.md").read_text()
    block = readme.split("<!-- results:begin -->\n", 1)[1].split("\n<!-- results:end -->", 1)[0]
    assert block == out.stdout.rstrip("\n"), (
        "README.md's results block differs from benchmarks/results_table.py: run it with --write_readme=true")
    # every report the table cites is in the index
    index = (ROOT / "docs" / "results" / "README.md").read_text()
    for report in re.findall(r"\]\(docs/results/([^)]+)\)", block):
        assert f"]({report})" in index, report
