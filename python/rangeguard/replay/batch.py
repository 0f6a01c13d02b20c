"""The replays ``rangeguard reproduce`` writes: one HTML file per scenario trajectory with every
method of that trajectory drawn together, ``<out>/replays/<simulator>/<scenario>_<trajectory>.html``
(and a Rerun recording beside it on request)."""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Sequence

__all__ = ["write_reproduce_replays"]


def write_reproduce_replays(out: Path, logs: Dict, scenarios: Sequence, simulator: str, *, rerun: bool = False,
                            quiet: bool = True) -> List[str]:
    """``logs``: {(scenario name, simulator): {method: [log paths]}} as reproduce collects them.
    Writes the replays of one simulator; returns their paths relative to ``out``, in run order."""
    from rangeguard.replay import load_run, write_replay

    by_name = {sc.name: sc for sc in scenarios}
    written: List[str] = []
    for (scn, sim), per_method in logs.items():
        if sim != simulator:
            continue
        groups: Dict[str, list] = {}
        for paths in per_method.values():
            for p in paths:
                run = load_run(p, scenario=by_name[scn])
                groups.setdefault(run.trajectory, []).append(run)
        for tr, runs in groups.items():
            rel = Path("replays") / sim / f"{scn}_{tr}.html"
            write_replay(runs, Path(out) / rel)
            written.append(str(rel))
            if rerun:
                from rangeguard.replay import write_rerun

                write_rerun(runs, (Path(out) / rel).with_suffix(".rrd"))
            if not quiet:
                print(f"replay {rel}", flush=True)
    return written
