"""Which lever makes the LLM-shaped DQN safer? Every screen cell against the env DQN and PPO.

    python scripts/screens.py results/reported/safety-screens [--out .../screens.md]
    python scripts/screens.py results/reported/student-start --baselines results/reported/defaults

Reads a grid of the ``safety-screens`` kind (``experiments/safety-screens.yml``: every cell
trained on EnvPool, evaluated on highway-env under the 50-episode held-out protocol). A grid
without its own env-reward cells names another with ``--baselines``: that grid's ``dqn-env``
and ``ppo-env``, which must have run on the same training seeds, are the baselines (first rows).

For each cell: its collision rate, return IQM and lane changes per episode with 95 % intervals (runs
drawn, then episodes within each drawn run; ``offline_llmrl.experiments.stats``), its
difference from the env DQN (``reference``, ``dqn-env``), and the targets of the defaults:

- collision rate at most 0.10, the upper end of its interval below the lower end of the env
  DQN's, and at most PPO-env's (the point estimate);
- return IQM at least 1.1x the env DQN's;
- lane changes per episode at most 0.6x the env DQN's.

A target is *met*, *missed* (by how much), or *not measured* (a cell with fewer than 2 runs).
Screens decide the defaults; the final 10-seed grid checks them.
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

MAX_COLLISION = 0.10
MIN_RETURN_RATIO = 1.1
MAX_LANE_RATIO = 0.6


def _runs(grid: Path, cell: str) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text())
            for p in sorted((grid / "cells").glob(f"{cell}__seed*/eval.json"))}


def _figures(runs: dict[str, dict], reps: int | None = None) -> dict:
    iqm, _ = iqm_and_mean([ev["mean_env_reward"] for ev in runs.values()], reps)
    return {"runs": len(runs), "iqm": iqm, "collision": rate(per_episode(runs, "crashed"), reps),
            "lanes": rate(per_episode(runs, "lane_changes"), reps)}


def _targets(f: dict, ref: dict, ppo: dict | None) -> list[str]:
    """Each target's verdict for one cell, against the env DQN ``ref`` and PPO-env ``ppo``."""
    if f["runs"] < 2 or ref["runs"] < 2:
        return ["not measured"] * 3
    col, ref_col = f["collision"], ref["collision"]
    problems = []
    if col.value > MAX_COLLISION:
        problems.append(f"{col.value:.3f} > {MAX_COLLISION:.2f}")
    if col.high >= ref_col.low:
        problems.append(f"upper end {col.high:.3f} not below the env DQN's {ref_col.low:.3f}")
    if ppo is not None and ppo["runs"] >= 2 and col.value > ppo["collision"].value:
        problems.append(f"above PPO-env's {ppo['collision'].value:.3f}")
    out = ["met" if not problems else "missed: " + "; ".join(problems)]
    ratio = f["iqm"].value / ref["iqm"].value
    out.append(f"{'met' if ratio >= MIN_RETURN_RATIO else 'missed'}: {ratio:.2f}x")
    lane = f["lanes"].value / ref["lanes"].value if ref["lanes"].value > 0 else float("inf")
    out.append(f"{'met' if lane <= MAX_LANE_RATIO else 'missed'}: {lane:.2f}x")
    return out


def _seeds(runs: dict[str, dict]) -> set[str]:
    return {name.rsplit("__seed", 1)[1] for name in runs}


def screens(grid: Path, reps: int | None = None, baselines: Path | None = None) -> list[str]:
    """The table's lines; ``reps`` bootstrap resamples per interval (the stats default);
    ``baselines``: the grid whose ``dqn-env`` and ``ppo-env`` the cells are measured against."""
    spec = yaml.safe_load((grid / "grid.yml").read_text())
    ref_name = spec.get("reference", "dqn-env")
    cells = [(c["name"], c.get("label", c["name"])) for c in spec["cells"]]
    runs = {name: _runs(grid, name) for name, _ in cells}
    if baselines is not None:
        base_spec = yaml.safe_load((baselines / "grid.yml").read_text())
        labels = {c["name"]: c.get("label", c["name"]) for c in base_spec["cells"]}
        seeds = set().union(*(_seeds(r) for r in runs.values()))
        base = []
        for name in ("dqn-env", "ppo-env"):
            if name in runs:
                raise SystemExit(f"{grid} has its own {name}; drop --baselines")
            got = _runs(baselines, name)
            if name == "dqn-env" and not got:
                raise SystemExit(f"{baselines} has no finished dqn-env run; name a grid that does")
            if got and not seeds <= _seeds(got):
                raise SystemExit(f"{baselines}'s {name} lacks training seeds "
                                 f"{', '.join(sorted(seeds - _seeds(got), key=int))} of {grid}; "
                                 "name a grid that ran them")
            if got:  # the same training seeds as the grid's cells, none beyond
                runs[name] = {k: v for k, v in got.items() if k.rsplit("__seed", 1)[1] in seeds}
                base.append((name, f"{labels.get(name, name)}, from {baselines.name}"))
        cells = base + cells
        ref_name = "dqn-env"
    check_protocol({k: v for r in runs.values() for k, v in r.items()}, what="grid")
    figs = {name: _figures(r, reps) for name, r in runs.items() if r}
    ref, ppo = figs.get(ref_name), figs.get("ppo-env")
    lines = ["| cell | runs | collision rate | minus env DQN | return IQM | minus env DQN | "
             "lane changes / episode | collision target | return target | lane-change target |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, label in cells:
        if name not in figs:
            lines.append(f"| {label} (`{name}`) | 0 | | | | | | not measured | not measured "
                         "| not measured |")
            continue
        f = figs[name]
        d_col = d_ret = "—"
        if ref is not None and name != ref_name and f["runs"] >= 2 and ref["runs"] >= 2:
            d_col = format_interval(compare_rates(per_episode(runs[name], "crashed"),
                                                  per_episode(runs[ref_name], "crashed"),
                                                  "lower", reps).difference)
            d_ret = format_interval(compare_scores(
                [ev["mean_env_reward"] for ev in runs[name].values()],
                [ev["mean_env_reward"] for ev in runs[ref_name].values()], "higher",
                reps).difference, 2)
        targets = (["baseline"] * 3 if name in (ref_name, "ppo-env") or ref is None
                   else _targets(f, ref, ppo))
        lines.append(f"| {label} (`{name}`) | {f['runs']} | {format_interval(f['collision'])} | "
                     f"{d_col} | {format_interval(f['iqm'], 2)} | {d_ret} | "
                     f"{format_interval(f['lanes'], 2)} | " + " | ".join(targets) + " |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grid", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--baselines", type=Path, default=None,
                    help="the grid whose dqn-env and ppo-env (same training seeds) are the baselines")
    args = ap.parse_args()
    text = "\n".join([
        "# Safety screens: trained on EnvPool, evaluated on highway-env", "",
        "Every run evaluated on highway-env's highway-fast-v0, 50 held-out episodes "
        "(seeds 10000-10049); 95 % stratified bootstrap intervals (runs, then episodes within "
        "each run; percentiles expanded for few runs). Targets of the defaults: collision rate "
        f"at most {MAX_COLLISION:.2f} with the upper end of its interval below the lower end of "
        f"the env DQN's, and at most PPO-env's; return IQM at least {MIN_RETURN_RATIO}x the env "
        f"DQN's; lane changes per episode at most {MAX_LANE_RATIO}x the env DQN's.", "",
        *screens(args.grid, baselines=args.baselines), ""])
    if args.out:
        args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
