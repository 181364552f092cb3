"""What a run was paid for each way its training episodes ended, by cell.

    python scripts/episode_ends.py results/reported/scenarios --cells intersection-env,intersection-llm

Reads each released run's ``episodes.csv`` (``episodes.csv.gz`` in a release: every training
episode, its length, collision, env return and shaped return) and sorts the episodes by how
they ended: a crash, the time limit (the longest episode the cell has, the env's duration), or
before the time limit without a crash (``goal``: the env ended it, e.g. intersection-v0 on
arrival). Per cell and ending: the episodes, their mean length, the mean env return and the
mean return the agent was trained on.
Where a shaped reward pays the time-limit episodes more than the goal ones, the agent is paid
for putting the goal off.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import json
import statistics
from pathlib import Path


def ends(rows: list[dict[str, str]]) -> dict[str, dict[str, float]]:
    limit = max(int(r["length"]) for r in rows)
    groups: dict[str, list[dict[str, str]]] = {"goal": [], "crash": [], "time limit": []}
    for r in rows:
        if int(float(r["collision"])):
            groups["crash"].append(r)
        elif int(r["length"]) < limit:
            groups["goal"].append(r)
        else:
            groups["time limit"].append(r)
    out = {}
    for end, rs in groups.items():
        if rs:
            out[end] = {"episodes": len(rs),
                        "length": round(statistics.fmean(int(r["length"]) for r in rs), 2),
                        "env_return": round(statistics.fmean(float(r["env_return"]) for r in rs), 2),
                        "trained_return": round(statistics.fmean(float(r["shaped_return"])
                                                                 for r in rs), 2)}
    return out


def episodes_files(cells: Path, cell: str) -> list[Path]:
    """Each run's ``episodes.csv``, else its gzipped copy (``episodes.csv.gz``, as released)."""
    runs = sorted(p for p in cells.glob(f"{cell}__seed*") if p.is_dir())
    found = [next((f for f in (r / "episodes.csv", r / "episodes.csv.gz") if f.is_file()), None)
             for r in runs]
    return [f for f in found if f is not None]


def read_rows(path: Path) -> list[dict[str, str]]:
    data = path.read_bytes()
    text = gzip.decompress(data).decode() if path.suffix == ".gz" else data.decode()
    return list(csv.DictReader(io.StringIO(text)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grid", type=Path, help="a grid's folder with cells/<cell>__seed<n>/")
    ap.add_argument("--cells", required=True, help="comma-separated cell names")
    ap.add_argument("--json", type=Path, help="also write the table here")
    args = ap.parse_args(argv)
    table = {}
    for cell in args.cells.split(","):
        files = episodes_files(args.grid / "cells", cell)
        if not files:
            ap.error(f"no {cell}__seed<n>/episodes.csv (or .csv.gz) under {args.grid / 'cells'}; "
                     "name a cell the grid has run")
        rows = [r for f in files for r in read_rows(f)]
        table[cell] = {"runs": len(files), **ends(rows)}
        print(f"{cell} ({len(files)} runs, {len(rows)} training episodes)")
        print(f"  {'end':<11} {'episodes':>8} {'length':>7} {'env return':>10} {'trained on':>10}")
        for end, m in table[cell].items():
            if end != "runs":
                print(f"  {end:<11} {m['episodes']:>8} {m['length']:>7.2f} {m['env_return']:>10.2f} "
                      f"{m['trained_return']:>10.2f}")
    if args.json:
        args.json.write_text(json.dumps(table, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
