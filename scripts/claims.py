"""The paper's claims, point by point, from committed grid folders: results/reported/CLAIMS.md.

    python scripts/claims.py --rq1 results/reported/rq1-5seed [--rq2 DIR] [--rq3 DIR]

Reads every run's ``eval.json`` (50 held-out episodes each, every episode kept) under
``<grid>/cells/`` and decides each claim from rliable's 95 % stratified bootstrap intervals
(``offline_llmrl.experiments.stats``): *reproduced* when the interval of the difference lies on
the paper's side, *reversed* when it lies on the other side, *not reproduced* when it covers no
difference. A grid that is not given is listed as not measured, with the command that runs it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.experiments.stats import (  # noqa: E402
    Interval,
    format_interval,
    iqm_and_mean,
    probability_of_improvement,
    rate,
)

OUT = Path(__file__).resolve().parents[1] / "results" / "reported" / "CLAIMS.md"


def load_cells(grid: Path) -> dict[str, list[dict]]:
    """cell -> the eval.json of each of its seeds, in seed order."""
    cells: dict[str, list[tuple[int, dict]]] = {}
    for ev_file in sorted((grid / "cells").glob("*/eval.json")):
        cell, _, seed = ev_file.parent.name.rpartition("__seed")
        cells.setdefault(cell, []).append((int(seed), json.loads(ev_file.read_text())))
    return {c: [ev for _, ev in sorted(v, key=lambda t: t[0])] for c, v in cells.items()}


def per_episode(evs: list[dict], key: str) -> list[list[float]]:
    return [[float(r[key]) for r in ev["per_episode"]] for ev in evs]


def better(p: Interval | None) -> str:
    """The verdict of a probability of improvement: above 0.5 with its whole interval, below it,
    or neither."""
    if p is None:
        return "not measured"
    if p.low > 0.5:
        return "reproduced"
    if p.high < 0.5:
        return "reversed"
    return "not reproduced (the interval covers 0.5)"


def fewer(x: Interval, y: Interval) -> str:
    """x below y with no overlap of the intervals: reproduced; above: reversed."""
    if x.high < y.low:
        return "reproduced"
    if x.low > y.high:
        return "reversed"
    return "not reproduced (the intervals overlap)"


def rq1_rows(grid: Path) -> list[str]:
    cells = load_cells(grid)
    llm, dqn = cells.get("dqn-llm", []), cells.get("dqn-env", [])
    spec = yaml.safe_load((grid / "grid.yml").read_text())
    n = {c: len(v) for c, v in cells.items()}
    lines = [f"Grid `{grid.as_posix()}` ({spec.get('title', '')}): "
             + ", ".join(f"{c} {k} seeds" for c, k in n.items())
             + f", {llm[0]['episodes'] if llm else '?'} evaluation episodes per run from seed "
             f"{llm[0].get('eval_seed', '?') if llm else '?'}.", ""]
    score = {c: [ev["mean_env_reward"] for ev in v] for c, v in cells.items()}
    lines += ["| agent | seeds | return IQM | return mean | collision rate | lane changes / ep |",
              "| --- | --- | --- | --- | --- | --- |"]
    for c in ("dqn-env", "ppo-env", "dqn-llm"):
        if c not in cells:
            continue
        iqm, mean = iqm_and_mean(score[c]) or (None, None)
        coll = rate(per_episode(cells[c], "crashed"))
        lanes = rate(per_episode(cells[c], "lane_changes"))
        lines.append(f"| {c} | {n[c]} | {format_interval(iqm, 2)} | {format_interval(mean, 2)} | "
                     f"{format_interval(coll)} | {format_interval(lanes, 2)} |")
    lines.append("")
    claims = []
    for ref in ("dqn-env", "ppo-env"):
        if llm and ref in cells:
            p = probability_of_improvement(score["dqn-llm"], score[ref])
            claims.append((f"RQ1: the combined LLM reward gives a higher evaluation return than "
                           f"{ref.upper().replace('-ENV', '')} on the env reward",
                           f"P(dqn-llm > {ref}) = {format_interval(p)}", better(p)))
    if llm and dqn:
        x = rate(per_episode(llm, "lane_changes"))
        y = rate(per_episode(dqn, "lane_changes"))
        claims.append(("More human-like: the LLM-shaped DQN changes lanes less than the env DQN",
                       f"lane changes / episode {format_interval(x, 2)} against "
                       f"{format_interval(y, 2)}", fewer(x, y)))
        x = rate(per_episode(llm, "crashed"))
        y = rate(per_episode(dqn, "crashed"))
        claims.append(("Safety-aware: the LLM-shaped DQN crashes less often than the env DQN",
                       f"collision rate {format_interval(x)} against {format_interval(y)}",
                       fewer(x, y)))
    lines += ["| claim | our figure (95 % interval) | verdict |", "| --- | --- | --- |"]
    lines += [f"| {c} | {f} | **{v}** |" for c, f, v in claims]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rq1", type=Path, required=True)
    ap.add_argument("--rq2", type=Path)
    ap.add_argument("--rq3", type=Path)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    root = Path(__file__).resolve().parents[1]
    rq1 = args.rq1.resolve().relative_to(root) if args.rq1.is_absolute() else args.rq1
    text = ["# The paper's claims, point by point", "",
            "Made by `python scripts/claims.py " + " ".join(sys.argv[1:]) + "` from the committed "
            "runs' `eval.json` files. Intervals: 95 % stratified bootstrap (rliable, 2000 "
            "samples, fixed seed); a collision rate or lane-change count resamples the episodes "
            "and the runs. Verdicts: *reproduced* where the whole interval lies on the paper's "
            "side, *reversed* where it lies on the other, *not reproduced* where it covers no "
            "difference.", "", "## RQ1 and behaviour (bundled model, amortized, 20k steps)", ""]
    text += rq1_rows(rq1)
    text += ["", "## RQ2 and RQ3", ""]
    for name, grid, what in (("rq2", args.rq2, "absolute against next-best, and the LLM weight "
                              "c of the combined reward (equal weights best)"),
                             ("rq3", args.rq3, "prompt variants change lane changes, headway "
                              "and speed")):
        if grid is None:
            text.append(f"- **{name.upper()}** ({what}): not measured under the 50-episode "
                        f"protocol yet. Command: `offline-llmrl experiment {name} --backend "
                        f"lookahead --timesteps 20000 --seeds 0-4 --jobs 2`.")
        else:
            text.append(f"- **{name.upper()}**: see `{grid}`.")
    args.out.write_text("\n".join(text) + "\n")
    print(args.out.read_text())


if __name__ == "__main__":
    main()
