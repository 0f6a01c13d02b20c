"""Headless Chromium for the browser tests (the replay page, the API reference): where it is, and one
run of it on a page."""

from __future__ import annotations

import shutil
import subprocess
from typing import Optional


def chromium_path() -> Optional[str]:
    """The Chromium (or Chrome) executable on PATH, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def run_chromium(url: str, *options: str) -> subprocess.CompletedProcess:
    """Chromium run headless without its sandbox on ``url`` with the switches ``options``, at most
    three minutes; stdout and stderr as text."""
    cmd = [chromium_path(), "--headless", "--no-sandbox", *options, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180)
