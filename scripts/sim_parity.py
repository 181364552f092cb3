"""Is an agent trained on EnvPool worse on highway-env than one trained on highway-env?

    python scripts/sim_parity.py results/reported/sim [--out results/reported/sim/parity.md]

Reads the ``sim`` grid's runs (``experiments/sim.yml``: each agent trained on both sims, all
evaluated on highway-env under the 50-episode held-out protocol) and, per agent, compares the
EnvPool-trained cell X with the highway-env-trained cell Y by the 95 % bootstrap interval of
the difference X - Y (``offline_llmrl.experiments.stats``): the IQM of the runs' mean returns,
and the collision rate and lane changes over runs x episodes (runs drawn, then episodes within
each drawn run). EnvPool is *worse* where an interval excludes zero on the bad side (a lower
return, more collisions), *better* where it excludes zero on the good side, else *no
difference found*. The training default follows: EnvPool where it is worse on neither.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.experiments.stats import (  # noqa: E402
    check_protocol,
    compare_rates,
    compare_scores,
    format_interval,
    iqm_and_mean,
    per_episode,
    rate,
)

PAIRS = (("env", "DQN, env reward"), ("llm", "DQN, combined reward (bundled model)"))


def _runs(grid: Path, cell: str) -> dict[str, dict]:
    out = {}
    for path in sorted((grid / "cells").glob(f"{cell}__seed*/eval.json")):
        out[path.parent.name] = json.loads(path.read_text())
    return out


def _verdict(cmp, bad: str) -> str:
    d = cmp.difference
    if cmp.runs[0] < 2 or cmp.runs[1] < 2:
        return "not measured"
    if (bad == "lower" and d.high < 0) or (bad == "higher" and d.low > 0):
        return "worse"
    if (bad == "lower" and d.low > 0) or (bad == "higher" and d.high < 0):
        return "better"
    return "no difference found"


def parity(grid: Path) -> tuple[list[str], dict[str, bool]]:
    lines = ["| agent | trained on | runs | return IQM | collision rate | lane changes / episode |",
             "|---|---|---|---|---|---|"]
    notes, ok = [], {}
    for prefix, label in PAIRS:
        x, y = _runs(grid, f"{prefix}-envpool"), _runs(grid, f"{prefix}-highway-env")
        if not x or not y:
            notes.append(f"- {label}: not measured (runs: EnvPool {len(x)}, highway-env {len(y)})")
            continue
        check_protocol({**x, **y})
        for sim, runs in (("EnvPool", x), ("highway-env", y)):
            iqm, _ = iqm_and_mean([ev["mean_env_reward"] for ev in runs.values()])
            lines.append(f"| {label} | {sim} | {len(runs)} | {format_interval(iqm, 2)} | "
                         f"{format_interval(rate(per_episode(runs, 'crashed')))} | "
                         f"{format_interval(rate(per_episode(runs, 'lane_changes')), 2)} |")
        ret = compare_scores([ev["mean_env_reward"] for ev in x.values()],
                             [ev["mean_env_reward"] for ev in y.values()], "higher")
        col = compare_rates(per_episode(x, "crashed"), per_episode(y, "crashed"), "lower")
        lane = compare_rates(per_episode(x, "lane_changes"), per_episode(y, "lane_changes"), "lower")
        v_ret, v_col = _verdict(ret, "lower"), _verdict(col, "higher")
        ok[prefix] = "worse" not in (v_ret, v_col) and "not measured" not in (v_ret, v_col)
        notes.append(
            f"- {label}, EnvPool minus highway-env ({len(x)} runs against {len(y)}): return IQM "
            f"{format_interval(ret.difference, 2)} ({v_ret}); collision rate "
            f"{format_interval(col.difference)} ({v_col}); lane changes "
            f"{format_interval(lane.difference, 2)} per episode.")
    return lines + [""] + notes, ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grid", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    lines, ok = parity(args.grid)
    worse = [p for p, good in ok.items() if not good]
    grid_file = args.grid / "grid.yml"
    want = len(yaml.safe_load(grid_file.read_text()).get("seeds", [])) if grid_file.is_file() else 0
    runs = {c: len(_runs(args.grid, c)) for p, _ in PAIRS for c in (f"{p}-envpool",
                                                                      f"{p}-highway-env")}
    short = {c: n for c, n in runs.items() if n < want}
    if worse or len(ok) < len(PAIRS):
        verdict = (f"not every agent measured, or EnvPool worse for {', '.join(worse) or 'none'}:"
                   " highway-env stays the training default")
    elif short:
        verdict = ("no difference found so far, but the grid is not complete ("
                   + ", ".join(f"{c} {n} of {want} runs" for c, n in short.items())
                   + "): highway-env stays the training default until every cell has its runs")
    else:
        verdict = ("EnvPool's agents are worse on neither return nor collisions: it can train "
                   "by default")
    text = "\n".join(["# Training on EnvPool against highway-env, evaluated on highway-env", "",
                      "All agents evaluated on highway-env's highway-fast-v0, 50 held-out "
                      "episodes each (seeds 10000-10049); 95 % stratified bootstrap intervals "
                      "(percentiles expanded for few runs).", "", *lines, "",
                      f"Verdict: {verdict}.", ""])
    if args.out:
        args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
