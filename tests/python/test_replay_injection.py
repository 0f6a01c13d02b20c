"""No script from data (docs/replay.md): names in run logs (the log's file
name, the h_ columns) reach the replay page as text, the embedded JSON cannot end its <script>
element, and the page's Content-Security-Policy runs only its own two scripts (by SHA-256, no
'unsafe-inline'). The browser part opens crafted pages in headless Chromium (see test_replay.py)
and checks that no payload ran and that the replay still works.
"""

from __future__ import annotations

import base64
import csv
import hashlib
import html
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rangeguard.experiments.panda import run_trajectory, save_run_csv
from rangeguard.scenarios import load_scenario

from headless_chromium import chromium_path  # (same folder)
from test_replay import _browser, _view_pixels  # noqa: E402  (same folder)

REPO = Path(__file__).resolve().parents[2]
RESULTS = Path(os.environ.get("RANGEGUARD_TEST_RESULTS", REPO / "build" / "test-results")) / "test_replay_injection"
STEPS = 120
# each payload, if it ever runs, leaves a mark the test looks for: document.title "2", <body data-x="2">
IMG = "<img src=x onerror=document.title=1+1>"
SCRIPT = '</script><script>document.body.setAttribute("data-x",1+1)</script><!--'
MARKS = ('data-x="2"', "<title>2</title>")


def _env():
    env = dict(os.environ)
    env.pop("RANGEGUARD_SCENARIOS", None)
    env.pop("RANGEGUARD_TRACEBACK", None)
    return env


@pytest.fixture(scope="module")
def crafted(tmp_path_factory):
    """Two S3/T1 logs whose file names and h_ column carry payloads (and __DATA__, a placeholder of the page)."""
    out = tmp_path_factory.mktemp("inject")
    sc = load_scenario("S3")
    runs = out / "runs" / "kinematic"
    paths = []
    for method, name in (("baseline", f"S3_T1_{IMG}.csv"), ("proposed", "S3_T1___DATA____VIEWER__.csv")):
        log = run_trajectory(sc, "T1", method, "kinematic", steps=STEPS)
        tmp = out / f"{method}.csv"
        save_run_csv(log, tmp)
        rows = list(csv.reader(open(tmp, newline="")))
        rows[0] = [f"h_{SCRIPT}{IMG}__DATA__" if c.startswith("h_") else c for c in rows[0]]
        runs.mkdir(parents=True, exist_ok=True)
        with open(runs / name, "w", newline="") as fh:
            csv.writer(fh).writerows(rows)
        tmp.unlink()
        paths.append(runs / name)
    page = out / "page.html"
    res = subprocess.run([sys.executable, "-m", "rangeguard.cli", "view", *map(str, paths), "-o", str(page)],
                         capture_output=True, text=True, env=_env(), timeout=300)
    assert res.returncode == 0, res.stderr
    return page


def _scripts(text: str):
    return re.findall(r"<script([^>]*)>(.*?)</script>", text, re.S)


def test_page_source_has_names_only_as_text(crafted):
    text = crafted.read_text(encoding="utf-8")
    # three script elements, exactly: the data, three.js and the viewer; no payload opened another
    scripts = _scripts(text)
    assert [a.strip() for a, _ in scripts] == ['type="application/json" id="rg-data"', "", ""]
    assert text.count("<script") == 3 and text.count("</script") == 3
    blob = scripts[0][1]
    assert "<" not in blob and ">" not in blob and "&" not in blob  # nothing in the data can close or comment it
    data = json.loads(blob)
    assert data["runs"][0]["method"] == IMG and data["runs"][1]["method"] == "__DATA____VIEWER__"
    labels = [s["label"] for s in data["plots"][0]["series"]]
    assert labels[0] == f"{IMG}: h {SCRIPT}{IMG}__DATA__"
    # the page's HTML (title, legend) has the names escaped, never as markup
    assert "<img" not in text and html.escape(IMG) in text
    head = text.split("<body", 1)[0]
    assert f"<title>S3 / T1: {html.escape(IMG)} vs __DATA____VIEWER__</title>" in head
    # the CSP: no 'unsafe-inline' for scripts; the hashes are those of the page's two scripts
    csp = re.search(r'http-equiv="Content-Security-Policy" content="([^"]*)"', text).group(1)
    script_src = re.search(r"script-src ([^;]*)", csp).group(1).split()
    assert "'unsafe-inline'" not in script_src and "'unsafe-eval'" not in script_src
    want = ["'sha256-" + base64.b64encode(hashlib.sha256(code.encode()).digest()).decode() + "'" for _, code in scripts[1:]]
    assert script_src == want
    assert "default-src 'none'" in csp


def _status(dom: str, res) -> dict:
    m = re.search(r'<pre id="rg-status">(.*?)</pre>', dom, re.S)
    assert m, f"page did not run (rc {res.returncode}): {res.stderr[-2000:]}"
    return json.loads(html.unescape(m.group(1)))


@pytest.mark.skipif(chromium_path() is None, reason="needs Debian's chromium (scripts/run-tests installs it)")
def test_payloads_do_not_run_and_the_replay_works(crafted):
    RESULTS.mkdir(parents=True, exist_ok=True)
    url = crafted.resolve().as_uri()
    dom, console, res = _browser(url + "#t=0.3", "--dump-dom")
    status = _status(dom, res)
    assert status["ready"] is True and status["errors"] == [], status
    assert status["frames"] > 5 and abs(status["time"] - 0.3) < 0.05, status
    assert console == [], console  # not even a CSP report: nothing tried to run
    for mark in MARKS:
        assert mark not in dom, mark
    assert "<img" not in dom  # the names are text everywhere, also in the readout the viewer writes
    readout = re.search(r'<div id="readout">(.*?)</div>', dom, re.S).group(1)
    assert html.escape(IMG, quote=False) in readout and "__DATA__" in readout
    png = RESULTS / "crafted_names.png"
    png.unlink(missing_ok=True)
    _, console, res = _browser(url + "#t=0.3", f"--screenshot={png}")
    assert png.is_file(), res.stderr[-2000:]
    px = _view_pixels(png)
    assert px.std() > 15, f"the 3-D view is nearly uniform (std {px.std():.1f})"


@pytest.mark.skipif(chromium_path() is None, reason="needs Debian's chromium (scripts/run-tests installs it)")
def test_csp_blocks_a_script_that_got_into_the_page(crafted, tmp_path):
    """Defence in depth: were markup ever to slip into the page, the CSP does not run it (inline
    script and event handler), while the page's own scripts (listed by hash) still run."""
    text = crafted.read_text(encoding="utf-8")
    tampered = tmp_path / "tampered.html"
    tampered.write_text(text.replace("</footer>", f"</footer><script>document.title=1+1</script>"
                                                  f'<img src=x onerror="document.body.setAttribute(\'data-x\',1+1)">'),
                        encoding="utf-8")
    dom, console, res = _browser(tampered.resolve().as_uri(), "--dump-dom")
    status = _status(dom, res)
    assert status["ready"] is True and status["errors"] == [], status
    for mark in MARKS:
        assert mark not in dom, mark
    assert any("Content Security Policy" in ln for ln in console), console  # the browser refused them
