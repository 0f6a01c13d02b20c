"""The user docs (README.md, docs/*.md) describe the project as it is: no work-log entries, nothing cited
from outside the repository, every file they name exists. History belongs in CHANGELOG.md and git."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "docs" / "api" / "README.md",
         ROOT / "docs" / "api" / "cpp_mainpage.md", ROOT / "fuzz" / "README.md"]

# work-log vocabulary: run names (bench7), numbered work rows (row 29), issue numbers, work sessions
WORK_LOG = re.compile(r"\bissue\s+\d+|\bbench\d+\b|\brows?\s+\d{2}\b|\bsessions?\b|\bdeliverable\b", re.I)
OUTSIDE = re.compile(r"\.\./shared|shared/DESIGN\.md|\bDESIGN\.md")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_work_log_and_nothing_from_outside(page):
    text = page.read_text()
    hits = [(i + 1, ln.strip()) for i, ln in enumerate(text.splitlines()) if WORK_LOG.search(ln) or OUTSIDE.search(ln)]
    assert not hits, f"{page.relative_to(ROOT)}: {hits[:5]}"


def test_bench_page_is_short_and_names_what_exists():
    text = (ROOT / "docs" / "bench.md").read_text()
    assert len(text.splitlines()) <= 250
    for section in ("## What is measured", "## How to read the output", "## Current figures", "## Profiling",
                    "## Why the hot path looks like this"):
        assert section in text, section
    scripts = set(re.findall(r"benchmarks/([a-z_]+\.py)", text))
    assert {"profile_replay.py", "profile_controller.py"} <= scripts
    for name in scripts:
        assert (ROOT / "benchmarks" / name).is_file(), name


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_named_docs_exist(page):
    text = page.read_text()
    for name in set(re.findall(r"\bdocs/([a-z0-9_/]+\.md)", text)):
        assert (ROOT / "docs" / name).is_file(), f"{page.relative_to(ROOT)} names docs/{name}"


def test_design_sections_cited_by_the_docs_exist():
    design = (ROOT / "docs" / "design.md").read_text()
    sections = set(re.findall(r"^## §(\d+)", design, flags=re.M))
    for page in PAGES:
        for n in re.findall(r"design\.md`? §(\d+)", page.read_text()):
            assert n in sections, f"{page.relative_to(ROOT)} cites docs/design.md §{n}"
