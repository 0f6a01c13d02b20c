"""Command-line helpers shared by the experiment commands: argument types that reject bad values
with a message, output folders that are checked before any work starts, and staged result folders
(see docs/scenario_format.md, "Results folders").

Argument types raise ``argparse.ArgumentTypeError`` (argparse turns it into a one-line error and
exit code 2); :func:`prepare_output_dir` raises :class:`OutputError` (an ``OSError``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Dict, Iterable, Iterator, List, Optional

__all__ = [
    "positive_int",
    "finite_float",
    "name_list",
    "OutputError",
    "prepare_output_dir",
    "remove_if_empty",
    "StagedOutput",
    "INCOMPLETE_MARKER",
    "STAGING_DIR",
    "MANIFEST",
]


# ---------------------------------------------------------------------- argument types
def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return v


def finite_float(minimum: Optional[float] = None, strict: bool = False) -> Callable[[str], float]:
    """argparse type: a finite number, optionally >= minimum (``strict``: > minimum)."""

    def parse(text: str) -> float:
        bound = "" if minimum is None else f" {'>' if strict else '>='} {minimum:g}"
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected a finite number{bound}, got {text!r}") from None
        if not math.isfinite(v) or (minimum is not None and (v <= minimum if strict else v < minimum)):
            raise argparse.ArgumentTypeError(f"expected a finite number{bound}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


def name_list(text: str) -> List[str]:
    """argparse type: a comma-separated list of at least one name, without duplicates."""
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of at least one name, got {text!r}")
    dup = sorted({v for v in values if values.count(v) > 1})
    if dup:
        raise argparse.ArgumentTypeError(f"duplicate entries {dup} in {text!r}")
    return values


# ---------------------------------------------------------------------- output folders
class OutputError(OSError):
    """An output folder that cannot be created or written."""


def prepare_output_dir(path, created: Optional[List[Path]] = None) -> Path:
    """Create ``path`` (with parents) and check that a file can be written into it, before any work.
    ``created`` (a list) receives the folders this call created, outermost first."""
    p = Path(path)
    try:
        if p.exists() and not p.is_dir():
            raise OutputError(f"output folder {p} exists and is not a folder")
        if created is not None:
            missing = [a for a in [p, *p.parents] if not a.exists()]
            created.extend(reversed(missing))
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".rangeguard-write-test-"):
            pass
    except OutputError:
        raise
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise OutputError(f"cannot write to output folder {p}: {reason}") from None
    return p


def remove_if_empty(folders: List[Path]) -> None:
    """Remove the folders (innermost first) that are still empty: undo :func:`prepare_output_dir`
    for a command that stopped before writing anything."""
    for f in reversed(folders):
        try:
            f.rmdir()
        except OSError:
            pass


#: Name of the marker file of an incomplete results folder.
INCOMPLETE_MARKER = "INCOMPLETE"
#: Staging folder of a run in progress, inside the output folder.
STAGING_DIR = "incomplete-run"
#: What the last complete run put into the output folder (top-level names), written last.
MANIFEST = ".rangeguard-manifest.json"


def _pid_alive(pid: int) -> bool:
    if pid <= 0 or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold SIGINT (Ctrl-C) back while the block runs; it is delivered right after."""
    can = hasattr(signal, "pthread_sigmask") and sys.platform != "win32"
    if can:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if can:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


class StagedOutput:
    """A results folder written all at once.

    A run writes into ``<out>/incomplete-run/``, which holds a marker file ``INCOMPLETE`` and a
    ``report.md`` that says INCOMPLETE from the start. :meth:`commit` moves the run's files into
    ``<out>`` (SIGINT held back meanwhile), removes what the previous complete run there had
    written and this one did not (listed in ``<out>/.rangeguard-manifest.json``; files changed
    since are kept), writes the new manifest and removes the staging folder. Until then ``<out>``
    keeps the previous complete results untouched. :meth:`abandon` (on Ctrl-C or an error) leaves
    the staging folder with its marker saying why.
    """

    def __init__(self, out, command: str, legacy_names: Iterable[str] = ()) -> None:
        self.out = prepare_output_dir(out)
        self.command = command
        self.legacy_names = list(legacy_names)
        self.staging = self.out / STAGING_DIR
        self.marker = self.staging / INCOMPLETE_MARKER
        if self.staging.exists():
            pid = self._marker_pid()
            if pid is not None and _pid_alive(pid):
                raise OutputError(f"another run (pid {pid}) is writing into {self.staging}; wait for it, choose "
                                  "another --out, or delete that folder if no run is going on")
            _remove(self.staging)  # a previous run's leftovers: replaced by this run
        self.staging.mkdir()
        self._write_marker("running", "")
        (self.staging / "report.md").write_text(
            "# INCOMPLETE: this run has not finished\n\n"
            f"Command: `{command}`, started {time.strftime('%Y-%m-%d %H:%M:%S')} (pid {os.getpid()}).\n"
            "The files in this folder are a partial run; the complete results are in the folder above.\n")

    def _marker_pid(self) -> Optional[int]:
        try:
            return int(json.loads(self.marker.read_text()).get("pid"))
        except (OSError, ValueError, TypeError, AttributeError):
            return None

    def _write_marker(self, state: str, reason: str) -> None:
        self.marker.write_text(json.dumps({
            "state": state, "reason": reason, "command": self.command, "pid": os.getpid(),
            "time": time.strftime("%Y-%m-%d %H:%M:%S"),
            "note": "this folder holds an incomplete run; nothing here is a complete result",
        }, indent=1) + "\n")

    @property
    def path(self) -> Path:
        """Where the run writes its files."""
        return self.staging

    def abandon(self, reason: str) -> None:
        """Mark the staging folder as an abandoned incomplete run (its report.md says INCOMPLETE)."""
        try:
            self._write_marker("abandoned", reason)
            rep = self.staging / "report.md"
            text = rep.read_text() if rep.is_file() else ""
            if not text.startswith("# INCOMPLETE"):
                text = f"# INCOMPLETE: {reason}\n\nThis report belongs to a run that did not finish.\n\n" + text
            else:
                text = text.replace("has not finished", f"did not finish ({reason})", 1)
            rep.write_text(text)
        except OSError:
            pass

    def _previous(self) -> Dict[str, Dict]:
        man = self.out / MANIFEST
        if man.is_file():
            try:
                return dict(json.loads(man.read_text()).get("entries", {}))
            except (OSError, ValueError, AttributeError):
                return {}
        # folders written before manifests existed: the names a run of this command writes
        return {n: {} for n in self.legacy_names if (self.out / n).exists()}

    @staticmethod
    def _stamp(p: Path) -> Dict:
        st = p.stat()
        return {"dir": p.is_dir(), "size": None if p.is_dir() else st.st_size, "mtime_ns": st.st_mtime_ns}

    def commit(self) -> List[str]:
        """Move the staged run into the output folder; returns the names moved."""
        names = sorted(p.name for p in self.staging.iterdir() if p.name != INCOMPLETE_MARKER)
        with _sigint_deferred():
            out_marker = self.out / INCOMPLETE_MARKER
            out_marker.write_text(f"moving a run into place (pid {os.getpid()}); if this file stays, the folder is "
                                  "a mix of two runs: run the command again\n")
            man = self.out / MANIFEST
            if man.exists():
                man.unlink()
            for name, stamp in self._previous().items():
                if name in names or name in (INCOMPLETE_MARKER, STAGING_DIR, MANIFEST) or "/" in name:
                    continue
                p = self.out / name
                if not p.exists():
                    continue
                if stamp and not stamp.get("dir") and self._stamp(p) != stamp:
                    continue  # changed since the last run wrote it: not ours any more
                _remove(p)
            entries = {}
            for name in names:
                dst = self.out / name
                if dst.exists() or dst.is_symlink():
                    _remove(dst)
                os.replace(self.staging / name, dst)
                entries[name] = self._stamp(dst)
            man.write_text(json.dumps({"command": self.command, "time": time.strftime("%Y-%m-%d %H:%M:%S"),
                                       "entries": entries}, indent=1) + "\n")
            _remove(self.staging)
            out_marker.unlink()
        return names
