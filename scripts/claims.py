"""The paper's claims, point by point, from committed grid folders: results/reported/CLAIMS.md.

    python scripts/claims.py --rq1 results/reported/defaults [--rq2 results/reported/rq2-10]
        [--rq3 results/reported/rq3-10]

Two pools of runs, each the cells of one or more grids, X - Y on the return IQM, the collision
rate and lane changes (printed, CLAIMS.md untouched):

    R=results/reported; python scripts/claims.py \
        --pool fresh=$R/student-start:fresh-cold-cache,$R/conservative-heldout:dqn-llm-fresh \
        --pool shipped=$R/student-start:shipped-cold-cache,$R/conservative-heldout:dqn-llm-shipped

Reads every run's ``eval.json`` (50 held-out episodes each, every episode kept) under
``<grid>/cells/`` and decides each claim from the 95 % bootstrap interval of the difference
between the two cells (``offline_llmrl.experiments.stats``; percentiles expanded for few
runs): the IQM of the runs' returns, each cell's runs resampled on their own; a collision
rate or lane-change count over runs x episodes, runs drawn and then episodes within each
drawn run. *Reproduced* only when that
interval excludes zero on the paper's side, *reversed* when it excludes zero on the other
side, *not reproduced* when it covers zero; P(improvement) is printed beside it. A cell whose
runs were evaluated differently (episodes, first seed) is refused, naming the runs. A grid
that is not given is listed as not measured, with the command that runs it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.experiments.stats import (  # noqa: E402
    REPS,
    Comparison,
    StatsError,
    check_protocol,
    compare_rates,
    compare_scores,
    format_interval,
    iqm_and_mean,
    iqm_note,
    per_episode,
    rate,
)

OUT = Path(__file__).resolve().parents[1] / "results" / "reported" / "CLAIMS.md"
Runs = Mapping[str, Mapping[str, Any]]  # run name -> its eval.json


def load_cells(grid: Path) -> dict[str, dict[str, dict]]:
    """cell -> {run folder name: its eval.json}, in seed order."""
    cells: dict[str, list[tuple[int, str, dict]]] = {}
    for ev_file in sorted((grid / "cells").glob("*/eval.json")):
        cell, _, seed = ev_file.parent.name.rpartition("__seed")
        cells.setdefault(cell, []).append((int(seed), ev_file.parent.name,
                                           json.loads(ev_file.read_text())))
    return {c: {name: ev for _, name, ev in sorted(v, key=lambda t: t[0])}
            for c, v in cells.items()}


def protocol(cells: Mapping[str, Runs]) -> tuple[int, int]:
    """The (episodes, first seed) every run of these cells was evaluated with; a cell, or the
    cells together, mixing protocols is a ``StatsError`` naming the runs."""
    for cell, runs in cells.items():
        check_protocol(runs, what=f"cell {cell}")
    every = {name: ev for runs in cells.values() for name, ev in runs.items()}
    check_protocol(every, what="the cells compared")
    first = next(iter(every.values()))
    return int(first["episodes"]), int(first["eval_seed"])


def returns(runs: Runs) -> list[float]:
    return [float(ev["mean_env_reward"]) for ev in runs.values()]


def compare(x: Runs, y: Runs, key: str | None, side: str, reps: int | None = None) -> Comparison:
    """X against Y on the claim that X is ``side`` of Y: the IQM of the runs' mean returns
    (``key`` None), or the rate of a per-episode figure over runs x episodes (``key``)."""
    protocol({"x": x, "y": y})
    if key is None:
        out = compare_scores(returns(x), returns(y), side, reps)
    else:
        out = compare_rates(per_episode(x, key), per_episode(y, key), side, reps,
                            names=(list(x), list(y)))
    assert out is not None
    return out


class PoolError(ValueError):
    """A --pool that does not name runs: one line naming the fix."""


def load_pool(spec: str) -> tuple[str, dict[str, dict]]:
    """``NAME=GRID:CELL[,GRID:CELL...]``: the pool's name and its runs, each named
    ``<grid folder>/<run>`` so that cells of one name in two grids stay apart."""
    name, eq, members = spec.partition("=")
    if not eq or not name or not members:
        raise PoolError(f"--pool {spec!r}: write NAME=GRID:CELL[,GRID:CELL...]")
    runs: dict[str, dict] = {}
    for member in members.split(","):
        grid, colon, cell = member.rpartition(":")
        if not colon or not grid or not cell:
            raise PoolError(f"--pool {name}: {member!r} is not GRID:CELL")
        found = load_cells(Path(grid)).get(cell)
        if not found:
            raise PoolError(f"--pool {name}: no finished run of cell {cell!r} in {grid} "
                            f"(cells/{cell}__seed<k>/eval.json)")
        runs.update({f"{Path(grid).name}/{run}": ev for run, ev in found.items()})
    return name, runs


def pool_rows(x: tuple[str, Runs], y: tuple[str, Runs], reps: int | None = None) -> list[str]:
    """Each pool's figures, then X - Y on the return IQM, the collision rate and lane changes
    with the 95 % interval of the difference (``compare``: each pool resampled on its own)."""
    (xn, xr), (yn, yr) = x, y
    lines = cell_table({xn: xr, yn: yr}, (xn, yn), ("collision", "lanes"), reps)
    lines += ["| difference | return IQM | collision rate | lane changes / ep |",
              "| --- | --- | --- | --- |"]
    diffs = [compare(xr, yr, None, "higher", reps), compare(xr, yr, "crashed", "lower", reps),
             compare(xr, yr, "lane_changes", "lower", reps)]
    cols = [f"{format_interval(c.difference, 3 if i == 1 else 2)} "
            f"({'covers 0' if c.verdict.startswith('not') else 'excludes 0'})"
            for i, c in enumerate(diffs)]
    return lines + [f"| {xn} - {yn} | " + " | ".join(cols) + " |"]


def simulators(cells: Mapping[str, Runs]) -> str:
    """Which simulator trained the runs and which evaluated them, from their ``eval.json``
    (older files without the keys: highway-env both, the only one there was)."""
    seen = sorted({(ev.get("sim", "highway-env"), ev.get("eval_sim", "highway-env"))
                   for runs in cells.values() for ev in runs.values()})
    return "; ".join(f"trained on {t}, evaluated on {e}" for t, e in seen)


RQ1_CELLS = ("dqn-env", "ppo-env", "dqn-llm", "ppo-llm")


Claim = tuple[str, str, Comparison]  # (the claim, "X - Y", the comparison)


def grid_header(grid: Path, cells: Mapping[str, Runs]) -> list[str]:
    """The grid, its runs per cell, the protocol and the simulators, and a warning where a
    cell has too few runs for a verdict at the 95 % level."""
    episodes, seed = protocol(cells)
    spec = yaml.safe_load((grid / "grid.yml").read_text())
    n = {c: len(v) for c, v in cells.items()}
    lines = [f"Grid `{grid.as_posix()}` ({spec.get('title', '')}): "
             + ", ".join(f"{c} {k} run{'' if k == 1 else 's'}" for c, k in n.items())
             + f", {episodes} evaluation episodes per run from seed {seed}, "
             + simulators(cells) + "; " + iqm_note(list(n.values())) + ".", ""]
    if n and min(n.values()) < 5:
        lines += [f"With {min(n.values())} run{'' if min(n.values()) == 1 else 's'} a cell, "
                  "the interval of a difference spans almost "
                  "every resample (the expanded percentile), and *reproduced* on the return "
                  "means that every run of X beats every run of Y, which two cells of one "
                  "distribution do by chance once in 20 at 3 runs against 3. A verdict at the "
                  "95 % level needs about 10 runs a cell.", ""]
    return lines


# per-episode figures a table may show beside the return: (column, eval.json key, digits)
COLUMNS = {"collision": ("collision rate", "crashed", 3),
           "lanes": ("lane changes / ep", "lane_changes", 2),
           "headway": ("time headway [s]", "mean_time_headway", 2),
           "speed": ("speed [m/s]", "mean_speed", 2)}


def cell_table(cells: Mapping[str, Runs], order: tuple[str, ...], columns: tuple[str, ...],
               reps: int | None = None) -> list[str]:
    """One row per cell of ``order`` that has runs: the IQM and mean of the runs' returns and
    each per-episode figure of ``columns`` over runs x episodes, with 95 % intervals."""
    heads = [COLUMNS[c][0] for c in columns]
    lines = ["| agent | runs | return IQM | return mean | " + " | ".join(heads) + " |",
             "| --- | --- | --- | --- | " + " | ".join("---" for _ in heads) + " |"]
    for c in order:
        if c not in cells:
            continue
        iqm, mean = iqm_and_mean(returns(cells[c]), reps) or (None, None)
        figures = [format_interval(rate(per_episode(cells[c], COLUMNS[k][1]), reps,
                                        names=list(cells[c])), COLUMNS[k][2]) for k in columns]
        lines.append(f"| {c} | {len(cells[c])} | {format_interval(iqm, 2)} | "
                     f"{format_interval(mean, 2)} | " + " | ".join(figures) + " |")
    return lines + [""]


def claim_table(claims: list[Claim]) -> list[str]:
    lines = ["| claim | X - Y | difference (95 % interval) | P(improvement) | verdict |",
             "| --- | --- | --- | --- | --- |"]
    for text, pair, cmp in claims:
        sign = ">" if cmp.side == "higher" else "<"
        digits = 3 if cmp.what == "rate" else 2
        lines.append(f"| {text} | {pair} | {cmp.what} {format_interval(cmp.difference, digits)} | "
                     f"P(X {sign} Y) = {format_interval(cmp.improvement)} | **{cmp.verdict}** |")
    return lines


def rq1_rows(grid: Path, reps: int | None = None) -> list[str]:
    cells = load_cells(grid)
    llm, dqn = cells.get("dqn-llm", {}), cells.get("dqn-env", {})
    lines = grid_header(grid, cells) + cell_table(cells, RQ1_CELLS, ("collision", "lanes"), reps)
    claims: list[Claim] = []
    for ref in ("dqn-env", "ppo-env"):
        if llm and ref in cells:
            claims.append((f"RQ1: the combined LLM reward gives a higher evaluation return than "
                           f"{ref.upper().replace('-ENV', '')} on the env reward",
                           f"dqn-llm - {ref}", compare(llm, cells[ref], None, "higher", reps)))
    if llm and dqn:
        claims.append(("More human-like: the LLM-shaped DQN changes lanes less than the env DQN",
                       "dqn-llm - dqn-env", compare(llm, dqn, "lane_changes", "lower", reps)))
        claims.append(("Safety-aware: the LLM-shaped DQN crashes less often than the env DQN",
                       "dqn-llm - dqn-env", compare(llm, dqn, "crashed", "lower", reps)))
    ppo_llm, ppo = cells.get("ppo-llm", {}), cells.get("ppo-env", {})
    if ppo_llm and ppo:  # the paper's agents are DQN and PPO: the same claims for PPO
        claims.append(("RQ1: the combined LLM reward gives PPO a higher evaluation return than "
                       "PPO on the env reward", "ppo-llm - ppo-env",
                       compare(ppo_llm, ppo, None, "higher", reps)))
        claims.append(("More human-like: the LLM-shaped PPO changes lanes less than the env PPO",
                       "ppo-llm - ppo-env", compare(ppo_llm, ppo, "lane_changes", "lower", reps)))
        claims.append(("Safety-aware: the LLM-shaped PPO crashes less often than the env PPO",
                       "ppo-llm - ppo-env", compare(ppo_llm, ppo, "crashed", "lower", reps)))
    return lines + claim_table(claims)


RQ2_CELLS = ("absolute", "next-best", "combined-c0.5", "combined-c1", "combined-c3")
# the paper's RQ2 claims on the return: (claim, X, Y)
RQ2_CLAIMS = (
    ("RQ2: the precise answer (absolute: 1 for the model's answer) gives a higher return than "
     "two answers (next-best: 0.5 for the second)", "absolute", "next-best"),
    ("RQ2: the combined reward (c = 1, the paper's) gives a higher return than the absolute "
     "LLM reward alone", "combined-c1", "absolute"),
    ("RQ2: equal weights (c = 1 = a = b) give a higher return than a lighter LLM weight "
     "(c = 0.5)", "combined-c1", "combined-c0.5"),
    ("RQ2: equal weights (c = 1 = a = b) give a higher return than a heavier LLM weight "
     "(c = 3, this package's default)", "combined-c1", "combined-c3"),
)


def measured(cells: Mapping[str, Runs], *names: str) -> bool:
    """Whether each of ``names`` has at least 2 runs: fewer give no interval."""
    return all(len(cells.get(c, {})) >= 2 for c in names)


def not_measured(text: str, x: str, y: str, cells: Mapping[str, Runs]) -> str:
    return (f"| {text} | {x} - {y} | not measured yet ({len(cells.get(x, {}))} and "
            f"{len(cells.get(y, {}))} runs; a verdict needs at least 2 each) | | |")


def rq2_rows(grid: Path, reps: int | None = None) -> list[str]:
    """RQ2, which shaping wins: the return of each reward, and the combined reward's LLM weight
    c against the env weights (a speed, b collision, both 1)."""
    cells = load_cells(grid)
    lines = grid_header(grid, cells) + cell_table(cells, RQ2_CELLS, ("collision", "lanes"), reps)
    table = claim_table([(text, f"{x} - {y}", compare(cells[x], cells[y], None, "higher", reps))
                         for text, x, y in RQ2_CLAIMS if measured(cells, x, y)])
    missing = [not_measured(text, x, y, cells) for text, x, y in RQ2_CLAIMS
               if not measured(cells, x, y)]
    return lines + table + missing


RQ3_CELLS = ("student-lookahead-default", "student-lookahead-conservative",
             "student-lookahead-aggressive")
CONSERVATIVE, AGGRESSIVE = "student-lookahead-conservative", "student-lookahead-aggressive"
# RQ3: the driving style of the prompt shows in the agent: (claim, per-episode key, side of
# the conservative style's agent against the aggressive one's)
RQ3_CLAIMS = (
    ("RQ3: the conservative prompt's agent changes lanes less than the aggressive prompt's",
     "lane_changes", "lower"),
    ("RQ3: the conservative prompt's agent keeps a longer time headway than the aggressive "
     "prompt's", "mean_time_headway", "higher"),
    ("RQ3: the conservative prompt's agent drives slower than the aggressive prompt's",
     "mean_speed", "lower"),
    ("RQ3: the conservative prompt's agent crashes less often than the aggressive prompt's",
     "crashed", "lower"),
)


def rq3_rows(grid: Path, reps: int | None = None) -> list[str]:
    """RQ3, does the prompt change behaviour: the conservative style's agent against the
    aggressive style's on lane changes, headway, speed and collisions."""
    cells = load_cells(grid)
    lines = grid_header(grid, cells) + cell_table(
        cells, RQ3_CELLS, ("collision", "lanes", "headway", "speed"), reps)
    pair = f"{CONSERVATIVE.removeprefix('student-lookahead-')} - " \
           f"{AGGRESSIVE.removeprefix('student-lookahead-')}"
    if not measured(cells, CONSERVATIVE, AGGRESSIVE):
        return lines + claim_table([]) + [not_measured(text, CONSERVATIVE, AGGRESSIVE, cells)
                                          for text, _, _ in RQ3_CLAIMS]
    return lines + claim_table([(text, pair, compare(cells[CONSERVATIVE], cells[AGGRESSIVE],
                                                      key, side, reps))
                                for text, key, side in RQ3_CLAIMS])


def relative(grid: Path, root: Path) -> Path:
    """``grid`` as written in CLAIMS.md: relative to the repository where it lies in it."""
    if grid.is_absolute() and grid.resolve().is_relative_to(root):
        return grid.resolve().relative_to(root)
    return grid


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rq1", type=Path)
    ap.add_argument("--pool", action="append", default=[], metavar="NAME=GRID:CELL[,GRID:CELL]",
                    help="twice: X - Y between two pools of runs, printed (not CLAIMS.md)")
    ap.add_argument("--rq2", type=Path)
    ap.add_argument("--rq3", type=Path)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--reps", type=int, default=REPS, help="bootstrap resamples")
    args = ap.parse_args(argv)
    if args.pool:
        if len(args.pool) != 2:
            print("error: --pool twice: X - Y needs two pools", file=sys.stderr)
            return 2
        try:
            print("\n".join(pool_rows(load_pool(args.pool[0]), load_pool(args.pool[1]),
                                       args.reps)))
        except (PoolError, StatsError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return 0
    if args.rq1 is None:
        print("error: give --rq1 GRID (the claims) or --pool twice (two pools)", file=sys.stderr)
        return 2
    root = Path(__file__).resolve().parents[1]
    text = ["# The paper's claims, point by point", "",
            "Made by `python scripts/claims.py " + " ".join(sys.argv[1:] if argv is None else argv)
            + "` from the committed runs' `eval.json` files. Each verdict comes from the 95 % "
            f"percentile bootstrap interval ({args.reps} resamples, fixed seed) of the difference "
            "X - Y between the two cells, each cell resampled on its own, its percentiles expanded "
            "for few runs (Hesterberg's expanded percentile interval: at 10 runs the 0.9th and "
            "99.1st, at 3 the whole range): for the return, the "
            "IQM of the runs' mean returns over resampled runs; for a collision rate or "
            "lane-change count, the rate over all episodes of all runs, resampling runs and "
            "then episodes within each drawn run (so the spread between seeds is in the "
            "interval). *Reproduced* only where that interval excludes zero on the paper's "
            "side, *reversed* where it excludes zero on the other side, *not reproduced* where "
            "it covers zero. P(improvement), the probability that a run of X is on the paper's "
            "side of a run of Y, is printed beside it; with 3 runs against 3 it can take only "
            "a few values, and its interval may have no width. The table's intervals: the plain "
            "95 % percentile bootstrap of one cell (rliable's over runs for the return; runs, "
            "then episodes within them, for the rates).", "",
            "## RQ1 and behaviour", ""]
    sections = (("rq2", args.rq2, rq2_rows, "RQ2: which shaping wins",
                 "absolute against next-best, and the LLM weight c of the combined reward "
                 "(equal weights best)"),
                ("rq3", args.rq3, rq3_rows, "RQ3: does the prompt change behaviour",
                 "prompt variants change lane changes, headway and speed"))
    try:
        text += rq1_rows(relative(args.rq1, root), args.reps)
        for name, grid, rows, title, what in sections:
            text += ["", f"## {title}", ""]
            if grid is None:
                text.append(f"- **{name.upper()}** ({what}): not measured under the 50-episode "
                            f"protocol yet. Command (10 seeds, the bundled model with the "
                            f"defaults, trained on EnvPool): `offline-llmrl experiment "
                            f"{name}-10 --jobs 2 --no-video`.")
            else:
                text += rows(relative(grid, root), args.reps)
    except StatsError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    args.out.write_text("\n".join(text) + "\n")
    print(args.out.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
