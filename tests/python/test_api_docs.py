"""The generated API reference (docs/api/README.md): scripts/build-api-docs builds the Sphinx (Python) and
Doxygen (C++) references with warnings as errors; the result has an entry for every public name, its
internal links resolve, and headless Chromium renders its main pages with their content.

Needs Sphinx (the test extra) and Debian's doxygen and chromium (scripts/run-tests installs them). Without
them the tests are skipped and say so, unless RANGEGUARD_REQUIRE_API_DOCS=1 (scripts/run-tests sets it),
which makes a missing tool a failure.
"""

from __future__ import annotations

import html.parser
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np
import pytest

import rangeguard
import rangeguard.robot

from headless_chromium import chromium_path, run_chromium  # (same folder)

ROOT = Path(__file__).resolve().parents[2]
REQUIRED = os.environ.get("RANGEGUARD_REQUIRE_API_DOCS") == "1"
RESULTS = Path(os.environ.get("RANGEGUARD_TEST_RESULTS", ROOT / "build" / "test-results")) / "test_api_docs"


def _missing_tools():
    missing = []
    if importlib.util.find_spec("sphinx") is None:
        missing.append("sphinx (pip install '.[test]')")
    if shutil.which("doxygen") is None:
        missing.append("doxygen (apt-get install doxygen)")
    return missing


def _need(what, missing):
    if missing:
        msg = f"needs {', '.join(missing)} for {what}"
        if REQUIRED:
            pytest.fail(msg + " (RANGEGUARD_REQUIRE_API_DOCS=1)")
        pytest.skip(msg)


@pytest.fixture(scope="module")
def api_html(tmp_path_factory):
    """Builds the reference once for this module; the html folder."""
    _need("the API reference", _missing_tools())
    out = tmp_path_factory.mktemp("api")
    env = dict(os.environ, PYTHON=sys.executable)
    res = subprocess.run([str(ROOT / "scripts" / "build-api-docs"), str(out)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, (f"scripts/build-api-docs failed (warnings are errors), rc {res.returncode}:\n"
                                 f"{res.stdout[-4000:]}\n{res.stderr[-8000:]}")
    return out / "html"


class _Links(html.parser.HTMLParser):
    """Collects link targets (href, src) and anchor names (id, name) of one page."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.targets, self.anchors, self.text = [], set(), []
        self._skip = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("id", "name"):
            if a.get(key):
                self.anchors.add(a[key])
        if tag in ("script", "style"):
            self._skip += 1
        for key in ("href", "src"):
            if a.get(key) is not None and not (tag == "link" and a.get("rel") in ("preconnect", "dns-prefetch")):
                self.targets.append(a[key])

    def handle_endtag(self, tag):
        if tag in ("script", "style") and self._skip:
            self._skip -= 1

    def handle_data(self, data):
        if not self._skip:
            self.text.append(data)


def _parse(page: Path) -> _Links:
    p = _Links()
    p.feed(page.read_text(encoding="utf-8", errors="replace"))
    return p


def _is_internal(target: str) -> bool:
    parts = urlsplit(target)
    return not parts.scheme and not parts.netloc and not target.startswith(("mailto:", "javascript:"))


def test_pages_exist(api_html):
    for rel in ("index.html", "genindex.html", "python/core.html", "python/robot.html", "python/tasks.html",
                "python/scenarios.html", "python/sim.html", "python/reference_solvers.html", "python/replay.html",
                "cpp/index.html", "cpp/annotated.html", "cpp/files.html",
                "cpp/classrangeguard_1_1SafetyFilter.html", "cpp/classrangeguard_1_1QpSolver.html",
                "cpp/classrangeguard_1_1RangeBasis.html", "cpp/classrangeguard_1_1robot_1_1SafeVelocityController.html",
                "cpp/classrangeguard_1_1robot_1_1RobotModel.html"):
        assert (api_html / rel).is_file(), rel


@pytest.mark.parametrize("module, page", [(rangeguard, "python/core.html"), (rangeguard.robot, "python/robot.html")])
def test_every_public_name_has_an_entry(api_html, module, page):
    anchors = _parse(api_html / page).anchors
    public = [n for n in module.__all__ if not n.startswith("_")]
    # a submodule's entry is its module section (rangeguard.se3: id "module-rangeguard.se3")
    missing = [n for n in public
               if f"{module.__name__}.{n}" not in anchors and f"module-{module.__name__}.{n}" not in anchors]
    assert not missing, f"{page} has no entry for {missing}"


def test_cpp_classes_document_their_members(api_html):
    text = " ".join(_parse(api_html / "cpp/classrangeguard_1_1SafetyFilter.html").text)
    for word in ("filter", "refilter", "build_problem", "make_output"):
        assert word in text, word
    text = " ".join(_parse(api_html / "cpp/classrangeguard_1_1robot_1_1SafeVelocityController.html").text)
    assert "step" in text and "reset" in text


def test_internal_links_resolve(api_html):
    pages = sorted(api_html.rglob("*.html"))
    assert len(pages) > 50, len(pages)
    parsed = {p.resolve(): _parse(p) for p in pages}
    broken, checked = [], 0
    for page, links in parsed.items():
        for target in links.targets:
            if not target or not _is_internal(target):
                continue
            parts = urlsplit(target)
            path = unquote(parts.path)
            dest = (page.parent / path).resolve() if path else page
            checked += 1
            if not dest.exists():
                broken.append(f"{page.relative_to(api_html.resolve())}: {target} (no file)")
                continue
            if parts.fragment and dest.suffix == ".html":
                anchors = parsed[dest].anchors if dest in parsed else _parse(dest).anchors
                if unquote(parts.fragment) not in anchors:
                    broken.append(f"{page.relative_to(api_html.resolve())}: {target} (no anchor)")
    assert checked > 1000, checked
    assert not broken, f"{len(broken)} broken internal links, e.g.:\n" + "\n".join(broken[:30])


def _browser(url: str, *extra: str):
    return run_chromium(url, "--disable-gpu", "--window-size=1280,900", "--hide-scrollbars",
                        "--virtual-time-budget=3000", *extra)


@pytest.mark.parametrize("rel, expected", [
    ("index.html", ["rangeguard API reference", "C++ API"]),
    ("python/core.html", ["SafetyFilter", "SafetyFilterSettings", "solve_qp"]),
    ("python/robot.html", ["SafeVelocityController", "RobotModel"]),
    ("cpp/index.html", ["rangeguard"]),
    ("cpp/classrangeguard_1_1SafetyFilter.html", ["SafetyFilter", "filter"]),
])
def test_pages_render_in_headless_chromium(api_html, rel, expected):
    _need("the browser test", [] if chromium_path() else ["chromium (apt-get install chromium)"])
    url = (api_html / rel).resolve().as_uri()
    res = _browser(url, "--dump-dom")
    dom = res.stdout
    assert "<body" in dom, f"no DOM from chromium (rc {res.returncode}): {res.stderr[-2000:]}"
    text = " ".join(_parse_text(dom).split())
    assert len(text) > 200, f"{rel}: only {len(text)} characters of text"
    for word in expected:
        assert word in text, f"{rel}: {word!r} not on the rendered page"
    RESULTS.mkdir(parents=True, exist_ok=True)
    png = RESULTS / (rel.replace("/", "_").replace(".html", ".png"))
    png.unlink(missing_ok=True)
    res = _browser(url, f"--screenshot={png}")
    assert png.is_file(), res.stderr[-2000:]
    from PIL import Image

    img = np.asarray(Image.open(png).convert("L"), dtype=float)
    ink = np.mean(img < 200)  # dark pixels: text, rules, code boxes
    assert ink > 0.01, f"{rel}: the page is nearly blank ({ink:.2%} dark pixels)"
    assert img.std() > 10, f"{rel}: the page is nearly uniform (std {img.std():.1f})"


def _parse_text(dom: str) -> str:
    p = _Links()
    p.feed(dom)
    return " ".join(p.text)
