"""Where a run's return comes from: highway-env's own reward terms, per episode, by cell.

    python scripts/reward_terms.py results/reported/scenarios --cells two-way-env,two-way-llm

Plays each released run's policy (``<grid>/cells/<cell>__seed<n>/model.zip``) again on the
held-out episodes its ``eval.json`` was measured on, on the run's evaluation simulator, and sums
highway-env's reward terms (``info["rewards"]``, each times its weight in the env's config) over
each episode. Where the env adds its weighted terms up unnormalized (two-way-v0), the terms sum
to the return; where it normalizes (the highway, the intersection), they show which term moved
but not by how much of the return. The return itself is printed beside them as a check (it
must match ``eval.json``'s). Per cell: the mean over runs x episodes, and the run means.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.env import episode_steps, make_raw_env  # noqa: E402
from offline_llmrl.runs import RunFolder  # noqa: E402


def run_terms(run: Path) -> dict:
    """Per-episode weighted reward terms of one run on its own evaluation episodes."""
    folder = RunFolder(run).require()
    cfg = folder.load_config()
    saved = folder.evaluation()
    env = make_raw_env(cfg.env_id, cfg.env_config, sim=cfg.eval_sim)
    policy = folder.policy(cfg)
    weights = env.unwrapped.config
    episodes = []
    try:
        for ep in range(saved["episodes"]):
            sums: dict[str, float] = {}
            total = 0.0
            for _, r, _, _, info in episode_steps(env, policy, saved["eval_seed"] + ep):
                total += r
                for name, term in info.get("rewards", {}).items():
                    sums[name] = sums.get(name, 0.0) + float(weights.get(name, 0)) * float(term)
            episodes.append({"return": total, **sums})
    finally:
        env.close()
    drift = max(abs(e["return"] - s["return"]) for e, s in zip(episodes, saved["per_episode"],
                                                              strict=True))
    return {"run": run.name, "episodes": episodes, "max_return_drift": drift}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grid", type=Path, help="a grid folder with cells/<cell>__seed<n>/")
    ap.add_argument("--cells", required=True, help="comma-separated cell names")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = {}
    for cell in args.cells.split(","):
        runs = sorted(p for p in (args.grid / "cells").glob(f"{cell}__seed*")
                      if RunFolder(p).is_finished())
        if not runs:
            sys.exit(f"reward_terms: no released run of cell {cell!r} under {args.grid}/cells; "
                     "name a cell with model.zip and eval.json")
        per_run = [run_terms(r) for r in runs]
        names = sorted({k for r in per_run for e in r["episodes"] for k in e})
        pooled = [e for r in per_run for e in r["episodes"]]
        out[cell] = {
            "runs": len(per_run),
            "episodes": len(pooled),
            "mean_per_episode": {k: round(statistics.fmean(e.get(k, 0.0) for e in pooled), 3)
                                 for k in names},
            "run_means": {r["run"]: {k: round(statistics.fmean(e.get(k, 0.0)
                                                               for e in r["episodes"]), 3)
                                     for k in names} for r in per_run},
            "max_return_drift": max(r["max_return_drift"] for r in per_run),
        }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    for cell, v in out.items():
        terms = "  ".join(f"{k} {x}" for k, x in v["mean_per_episode"].items())
        print(f"{cell:22s} runs {v['runs']} episodes {v['episodes']}  {terms}  "
              f"(return drift from eval.json {v['max_return_drift']:.2g})")


if __name__ == "__main__":
    main()
