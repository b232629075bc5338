"""The guide cannot drift from the code: every command block of README.md and docs/ marked runnable runs (each
page's blocks in order, in a fresh folder, with the installed ``ctem``), every relative link and anchor resolves,
and the README stays a page a newcomer reads in five minutes.

A block is runnable when the line before its opening fence is ``<!-- runnable -->``; it runs under
``bash -euo pipefail`` with ``CI`` set (no progress bars), so any failing command fails the test, naming the
page and the block."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARK = "<!-- runnable -->"
README_MAX_LINES = 200


def blocks(page: Path) -> list[tuple[int, str, bool]]:
    """(line number, code, runnable) of every fenced block of ``page``."""
    lines = page.read_text().split("\n")
    out, i = [], 0
    while i < len(lines):
        if lines[i].startswith("```"):
            start = i
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            runnable = start > 0 and lines[start - 1].strip() == MARK
            out.append((start + 1, "\n".join(lines[start + 1:j]), runnable))
            i = j + 1
        else:
            i += 1
    return out


RUNNABLE = {p: [b for b in blocks(p) if b[2]] for p in PAGES}


def test_some_pages_have_runnable_blocks():
    assert sum(map(len, RUNNABLE.values())) >= 3


@pytest.mark.parametrize("page", [p for p in PAGES if RUNNABLE[p]], ids=lambda p: p.name)
def test_runnable_blocks_run(tmp_path, page):
    bin_dir = str(Path(sys.executable).parent)
    env = dict(os.environ, CI="1", OMP_NUM_THREADS="1", PATH=bin_dir + os.pathsep + os.environ.get("PATH", ""))
    for line, code, _ in RUNNABLE[page]:
        r = subprocess.run(["bash", "-euo", "pipefail", "-c", code], cwd=tmp_path, env=env, capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, f"{page.name}, block at line {line} failed:\n{code}\n--- stderr:\n{r.stderr[-3000:]}"


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lstrip("#").strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    out, fence = set(), False
    for line in page.read_text().split("\n"):
        if line.startswith("```"):
            fence = not fence
        elif not fence and re.match(r"^#{1,6} ", line):
            out.add(slug(line))
    return out


LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_relative_links_resolve(page):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    broken = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z]+:", target):  # http:, mailto:, ...
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(target)
    assert not broken, f"{page.name}: broken links {broken}"


def test_readme_is_short():
    n = len((ROOT / "README.md").read_text().splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines (at most {README_MAX_LINES}: the rest belongs in docs/)"
