"""Command-line helpers shared by the experiment commands: argument types that reject bad values
with a message, output folders that are checked before any work starts, and staged result folders
(see docs/scenario_format.md, "Results folders").

Argument types raise ``argparse.ArgumentTypeError`` (argparse turns it into a one-line error and
exit code 2); :func:`prepare_output_dir` raises :class:`OutputError` (an ``OSError``).
"""

from __future__ import annotations

import argparse
import hashlib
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
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Sequence

__all__ = [
    "positive_int",
    "nonnegative_int",
    "finite_float",
    "name_list",
    "set_description",
    "add_out_option",
    "add_quiet_option",
    "command_line",
    "run_command",
    "report_failure",
    "exit_code",
    "OutputError",
    "prepare_output_dir",
    "remove_if_empty",
    "StagedOutput",
    "stop_pool",
    "OutputFolder",
    "check_output_folder",
    "direct_output",
    "INCOMPLETE_MARKER",
    "STAGING_DIR",
    "MANIFEST",
]


# ---------------------------------------------------------------------- argument types
def _integer(text: str, minimum: int) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
    if v < minimum:
        raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _integer(text, 1)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _integer(text, 0)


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


# ---------------------------------------------------------------------- commands
def set_description(parser: argparse.ArgumentParser, text: str) -> argparse.ArgumentParser:
    """Give ``parser`` the description ``text`` with its white space folded to single spaces (``--help``
    wraps it again), so that a command's description can be written as one indented block."""
    parser.description = " ".join(text.split())
    return parser


def add_out_option(parser: argparse.ArgumentParser) -> None:
    """``--out``: the output folder, default ``results/``."""
    parser.add_argument("--out", default="results", help="output folder (default results/)")


def add_quiet_option(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bar."""
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def command_line(command: str, args: argparse.Namespace,
                 add_arguments: Callable[[argparse.ArgumentParser], argparse.ArgumentParser]) -> str:
    """``command`` (e.g. "rangeguard reproduce") with the options of ``args`` that differ from the defaults
    of the parser ``add_arguments`` builds: flags bare, lists comma-joined, anything else as its str."""
    defaults = vars(add_arguments(argparse.ArgumentParser()).parse_args([]))
    parts = [command]
    for k, v in vars(args).items():
        if k not in defaults or v == defaults[k]:
            continue
        opt = "--" + k.replace("_", "-")
        if isinstance(v, bool):
            parts.append(opt)
        elif isinstance(v, list):
            parts.append(f"{opt} {','.join(map(str, v))}")
        else:
            parts.append(f"{opt} {v}")
    return " ".join(parts)


def run_command(prog: str, add_arguments: Callable[[argparse.ArgumentParser], argparse.ArgumentParser],
                run: Callable[[argparse.Namespace], int], argv: Optional[Sequence[str]] = None) -> int:
    """The ``main()`` of an experiment command: parse ``argv`` (None: ``sys.argv[1:]``) with the options
    ``add_arguments`` adds to a parser named ``prog``, then return ``run(args)``, the exit code."""
    return run(add_arguments(argparse.ArgumentParser(prog=prog)).parse_args(argv))


def report_failure(command: str, message: str, report) -> int:
    """Print ``<command>: <message>; see <report>`` to stderr (a run that finished with failures);
    returns 1, that run's exit code."""
    print(f"{command}: {message}; see {report}", file=sys.stderr)
    return 1


def exit_code(command: str, problem: str, report) -> int:
    """The exit code of a run that finished and wrote ``report``: 0 when ``problem`` is empty, else 1
    after :func:`report_failure` printed the problem."""
    return report_failure(command, problem, report) if problem else 0


# ---------------------------------------------------------------------- worker pools
def stop_pool(ex) -> None:
    """Stop a ``concurrent.futures.ProcessPoolExecutor`` now (Ctrl-C, an error): cancel the work not
    started and terminate its own worker processes, by handle. (``shutdown()`` drops the executor's
    list of processes, so it is read first.)"""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    try:
        ex.shutdown(wait=False, cancel_futures=True)
    except Exception:  # noqa: BLE001 - stopping anyway
        pass
    for p in procs:
        try:
            p.terminate()
        except Exception:  # noqa: BLE001 - already gone
            pass
    for p in procs:
        try:
            p.join(timeout=5)
        except Exception:  # noqa: BLE001
            pass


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
#: Every file rangeguard wrote into the output folder, with its SHA-256 (see :class:`OutputFolder`).
MANIFEST = ".rangeguard-manifest.json"
MANIFEST_FORMAT = 2
_OUT_MARKER_TEXT = "moving a run into place"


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


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files_under(folder: Path) -> List[str]:
    """Relative paths (with /) of the files and symlinks under ``folder``, sorted."""
    out = []
    for root, dirs, files in os.walk(folder):
        r = Path(root)
        for d in list(dirs):
            if (r / d).is_symlink():
                files.append(d)
                dirs.remove(d)
        for f in files:
            out.append((r / f).relative_to(folder).as_posix())
    return sorted(out)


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


def command_name(command: str) -> str:
    """'rangeguard reproduce' of a command line 'rangeguard reproduce --out x ...'."""
    return " ".join(command.split()[:2]) or command


class OutputFolder:
    """The files rangeguard wrote into one output folder: ``<out>/.rangeguard-manifest.json`` lists
    every one of them (path relative to ``<out>``, SHA-256, the command that wrote it).

    The rules (docs/scenario_format.md, "Results folders"): a command writes only into a folder
    that is missing, empty, or has this manifest (rangeguard's own earlier output; several commands
    may share one, ``results/`` is the default of most). It overwrites or deletes only a file the
    manifest lists with the file's current hash; any other file (yours, or one you changed since) is
    never touched, and a run that would have to replace one is refused with :class:`OutputError`
    naming it. A subfolder with a manifest of its own (``results/campaign``) is another results
    folder and left alone."""

    def __init__(self, out) -> None:
        self.out = Path(out)
        self.man = self.out / MANIFEST
        self.entries: Dict[str, Dict] = {}
        self.has_manifest = self.man.is_file() and not self.man.is_symlink()
        if self.has_manifest:
            try:
                d = json.loads(self.man.read_text())
                if not (isinstance(d, dict) and d.get("format") == MANIFEST_FORMAT and isinstance(d.get("files"), dict)):
                    raise ValueError("not a file list")
                self.entries = {str(k): dict(v) for k, v in d["files"].items() if isinstance(v, dict)}
            except (OSError, ValueError, TypeError, AttributeError):
                raise OutputError(
                    f"{self.man} is not a file list this rangeguard can read (an older version wrote it, or it was "
                    f"edited), so nothing in {self.out} is known to be rangeguard's: move the folder away or choose "
                    "another --out") from None

    # ---- what is ours
    def is_ours(self, rel: str) -> bool:
        """The file ``rel`` is absent, or rangeguard wrote it and it is unchanged since."""
        p = self.out / rel
        if not (p.exists() or p.is_symlink()):
            return True
        e = self.entries.get(rel)
        if e is None or p.is_symlink() or not p.is_file():
            return False
        try:
            return _sha256(p) in {e.get("sha256"), *e.get("also", [])}
        except OSError:
            return False

    def _reason(self, rel: str) -> str:
        p = self.out / rel
        if rel in self.entries and p.is_file() and not p.is_symlink():
            return f"{p} was changed after {self.entries[rel].get('command', 'rangeguard')} wrote it"
        return f"{p} was not written by rangeguard"

    @staticmethod
    def _staging_is_ours(d: Path) -> bool:
        return d.is_dir() and not d.is_symlink() and (d / INCOMPLETE_MARKER).is_file()

    def _ignorable(self, p: Path) -> bool:
        """Entries of ``<out>`` that do not make it someone else's folder."""
        if p.name == MANIFEST or p.name.startswith(".rangeguard-write-test-") or p.name == MANIFEST + ".tmp":
            return True
        if p.name == STAGING_DIR:
            return self._staging_is_ours(p)
        if p.name == INCOMPLETE_MARKER and p.is_file():
            try:
                return p.read_text(errors="replace").startswith(_OUT_MARKER_TEXT)
            except OSError:
                return False
        # another results folder inside this one (results/campaign inside results)
        return p.is_dir() and not p.is_symlink() and (p / MANIFEST).is_file()

    def check_folder(self, command: str) -> None:
        """Refuse (OutputError) a folder that is neither missing, empty nor rangeguard's results folder."""
        if not self.out.exists() or self.has_manifest:
            return
        others = sorted(p.name for p in self.out.iterdir() if not self._ignorable(p))
        if others:
            more = f" and {len(others) - 1} more" if len(others) > 1 else ""
            raise OutputError(
                f"{self.out} is not empty ({self.out / others[0]}{more}) and is not a rangeguard results folder; "
                f"{command} writes only into an empty or new folder or into its own earlier results: "
                "choose another --out")

    def check_targets(self, rels: Iterable[str], command: str, during: str = "") -> None:
        """Refuse (OutputError) to replace any of ``rels`` that is not ours (see :meth:`is_ours`)."""
        for rel in rels:
            if not self.is_ours(rel):
                raise OutputError(f"{self._reason(rel)}; {command} never overwrites or deletes such a file{during}: "
                                  f"move it away (or delete it) and run again, or choose another --out")
            parts = rel.split("/")
            for i in range(1, len(parts)):  # a file or link where the run needs a folder
                q = self.out.joinpath(*parts[:i])
                if q.is_symlink() or (q.exists() and not q.is_dir()):
                    raise OutputError(f"{q} is in the way of {self.out / rel} ({command} needs a folder there){during}: "
                                      "move it away and run again, or choose another --out")

    # ---- manifest
    def save(self) -> None:
        tmp = self.man.with_name(MANIFEST + ".tmp")
        tmp.write_text(json.dumps({
            "format": MANIFEST_FORMAT,
            "note": "files rangeguard wrote here, with their SHA-256; rangeguard replaces or deletes only these, "
                    "and only while unchanged",
            "time": time.strftime("%Y-%m-%d %H:%M:%S"),
            "files": dict(sorted(self.entries.items()))}, indent=1) + "\n")
        os.replace(tmp, self.man)

    def record(self, rels: Iterable[str], command: str, before: Optional[Dict[str, Optional[str]]] = None) -> None:
        """Add the files ``rels`` (those that exist) as written by ``command``; with ``before`` ({rel:
        hash or None} taken before the command ran), only those it changed or created."""
        for rel in rels:
            p = self.out / rel
            if p.is_symlink() or not p.is_file():
                continue
            h = _sha256(p)
            if before is not None and before.get(rel) == h and rel in self.entries:
                continue
            self.entries[rel] = {"sha256": h, "size": p.stat().st_size, "command": command}

    def hashes(self, rels: Iterable[str]) -> Dict[str, Optional[str]]:
        out: Dict[str, Optional[str]] = {}
        for rel in rels:
            p = self.out / rel
            out[rel] = _sha256(p) if p.is_file() and not p.is_symlink() else None
        return out


def check_output_folder(out, command: str) -> OutputFolder:
    """:class:`OutputFolder` of ``out`` after its folder-level check (before any work)."""
    f = OutputFolder(out)
    f.check_folder(command)
    return f


@contextmanager
def direct_output(out, command: str, names: Iterable[str]) -> Iterator[OutputFolder]:
    """For a command that writes a few known files straight into ``out``: refuse before the work
    if the folder is not rangeguard's or one of ``names`` is not ours, and record what the command
    wrote in the manifest afterwards (also when it stopped with an error)."""
    names = list(names)
    folder = check_output_folder(out, command)
    folder.check_targets(names, command)
    before = folder.hashes(names)
    try:
        yield folder
    finally:
        if folder.out.is_dir():
            folder.record(names, command, before)
            if folder.entries or folder.has_manifest:
                try:
                    folder.save()
                except OSError:
                    pass


class StagedOutput:
    """A results folder written all at once.

    A run writes into ``<out>/incomplete-run/``, which holds a marker file ``INCOMPLETE`` and a
    ``report.md`` that says INCOMPLETE from the start. :meth:`commit` moves the run's files into
    ``<out>`` (SIGINT held back meanwhile), removes what the previous run of this command there had
    written and this one did not, and records every file with its SHA-256 in
    ``<out>/.rangeguard-manifest.json`` (:class:`OutputFolder`). A file rangeguard did not write,
    or one changed since, is never replaced or deleted: the run is refused up front (the folder is
    neither empty nor rangeguard's, or a top-level file among ``legacy_names``, the names this
    command writes, is not ours) or, for a clash found only at the end, :meth:`commit` raises
    :class:`OutputError` and leaves the complete run in the staging folder. Until then ``<out>``
    keeps the previous complete results untouched. :meth:`abandon` (on Ctrl-C or an error; the block
    :meth:`running` does it) leaves the staging folder with its marker saying why.
    """

    def __init__(self, out, command: str, legacy_names: Iterable[str] = ()) -> None:
        self.out = prepare_output_dir(out)
        self.command = command
        self.name = command_name(command)
        self.legacy_names = list(legacy_names)
        self.staging = self.out / STAGING_DIR
        self.marker = self.staging / INCOMPLETE_MARKER
        folder = check_output_folder(self.out, self.name)
        if folder.has_manifest:  # a file among the names this command writes that is not ours: refused now
            tops = [n for n in self.legacy_names if (self.out / n).is_symlink() or (self.out / n).is_file()]
            folder.check_targets(tops, self.name)
        if self.staging.exists() or self.staging.is_symlink():
            if not OutputFolder._staging_is_ours(self.staging):
                raise OutputError(f"{self.staging} exists but is not a rangeguard staging folder (no {INCOMPLETE_MARKER} "
                                  "marker in it); move it away or choose another --out")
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

    @contextmanager
    def running(self) -> Iterator[Path]:
        """The block that writes the run into :attr:`path` (yielded): on an error it marks the run
        abandoned (:meth:`abandon`) and raises the error again; on Ctrl-C it raises a KeyboardInterrupt
        whose message says that ``<out>`` is unchanged and where the partial run is."""
        try:
            yield self.staging
        except KeyboardInterrupt:
            self.abandon("interrupted (Ctrl-C)")
            raise KeyboardInterrupt(f"interrupted; {self.out} is unchanged, the partial run is in {self.staging} "
                                    f"(marked {self.marker})") from None
        except BaseException as exc:
            self.abandon(f"stopped by an error: {type(exc).__name__}: {exc}")
            raise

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

    def commit(self) -> List[str]:
        """Move the staged run into the output folder; returns the top-level names moved. Raises
        :class:`OutputError` (the run stays complete in the staging folder) if that would replace
        or delete a file rangeguard did not write or that was changed since."""
        new = [r for r in _files_under(self.staging) if r != INCOMPLETE_MARKER]
        folder = OutputFolder(self.out)
        folder.check_folder(self.name)
        try:
            folder.check_targets(new, self.name, during=f" (this run is complete in {self.staging}, not moved)")
        except OutputError as exc:
            self._write_marker("complete, not moved", str(exc))
            raise
        new_hash = {r: _sha256(self.staging / r) for r in new}
        stale = [r for r, e in folder.entries.items() if e.get("command") == self.name and r not in new_hash]
        with _sigint_deferred():
            out_marker = self.out / INCOMPLETE_MARKER
            out_marker.write_text(f"{_OUT_MARKER_TEXT} (pid {os.getpid()}); if this file stays, the folder is a mix of "
                                  "two runs: run the command again\n")
            # the manifest first lists both versions of every file, so a process killed midway leaves
            # a folder whose every file is still known to be rangeguard's
            for r, h in new_hash.items():
                old = folder.entries.get(r, {})
                also = [x for x in [old.get("sha256"), *old.get("also", [])] if x and x != h]
                folder.entries[r] = {"sha256": h, "size": (self.staging / r).stat().st_size, "command": self.name,
                                     **({"also": also} if also else {})}
            folder.save()
            for r in new:
                dst = self.out / r
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(self.staging / r, dst)
            for r in stale:  # what the previous run of this command wrote and this one did not
                p = self.out / r
                if folder.is_ours(r):
                    if p.exists() or p.is_symlink():
                        p.unlink()
                        self._prune(p.parent)
                    del folder.entries[r]
                else:  # changed since it was written: yours now, kept
                    del folder.entries[r]
            for r in new_hash:
                folder.entries[r].pop("also", None)
            folder.save()
            _remove(self.staging)
            out_marker.unlink()
        return sorted({r.split("/")[0] for r in new})

    def _prune(self, d: Path) -> None:
        """Remove folders emptied by the stale-file removal, up to (not including) ``<out>``."""
        out = self.out.resolve()
        while d.resolve() != out and out in d.resolve().parents:
            try:
                d.rmdir()
            except OSError:
                return
            d = d.parent
