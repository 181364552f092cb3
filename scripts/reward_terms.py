"""Where a run's return comes from: highway-env's own reward terms, per episode, by cell.

    python scripts/reward_terms.py results/reported/scenarios --cells two-way-env,two-way-llm

Plays each released run's policy (``<grid>/cells/<cell>__seed<n>/model.zip``) again on the
held-out episodes its ``eval.json`` was measured on, on the run's evaluation simulator, and sums
highway-env's reward terms (``info["rewards"]``, each times its weight in the env's config) over
each episode. Where the env adds its weighted terms up unnormalized (two-way-v0), the terms sum
to the return; where it normalizes (the highway, the intersection), they show which term moved
but not by how much of the return. The return itself is printed beside them as a check (it
must match ``eval.json``'s). Per cell: the mean over runs x episodes, and the run means.

    python scripts/reward_terms.py results/reported/scenarios --cells intersection-llm \
        --teacher lookahead-conservative

``--teacher lookahead-<style>`` (or ``rules-<style>``) also asks that backend at every step of
the replay what it would do, and counts, per episode, the steps the ego stands (below
``STOPPED`` m/s), and the steps it takes the teacher's answer, standing and moving: the LLM term
of the combined reward as the teacher would pay it (the run's own LLM agreed with it on about
0.95-0.98 of its audited steps, ``summary.json``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.actions import env_action_index  # noqa: E402
from offline_llmrl.backends import backend_class  # noqa: E402
from offline_llmrl.env import episode_steps, make_raw_env  # noqa: E402
from offline_llmrl.projection import STYLE_HORIZONS  # noqa: E402
from offline_llmrl.runs import RunFolder  # noqa: E402
from offline_llmrl.scene import STYLE_HEADWAYS, Scene  # noqa: E402

STOPPED = 1.0  # [m/s] below this the ego stands
TEACHER_STYLES = {"lookahead": STYLE_HORIZONS, "rules": STYLE_HEADWAYS}  # each backend's styles


def teacher_of(name: str):
    """``lookahead-<style>`` or ``rules-<style>``: that backend's ``order``, ``scene ->
    actions, best first`` (the backends fall back to the default style; this refuses)."""
    kind, _, style = name.partition("-")
    styles = TEACHER_STYLES.get(kind, STYLE_HORIZONS)
    if kind not in TEACHER_STYLES or style not in styles:
        raise SystemExit(f"reward_terms: unknown teacher {name!r}; use lookahead-<style> or "
                         f"rules-<style>, style one of {', '.join(sorted(styles))}")
    return backend_class(kind)(style=style).order


def run_terms(run: Path, teacher=None) -> dict:
    """Per-episode weighted reward terms of one run on its own evaluation episodes; with a
    ``teacher`` (``scene -> actions``), the steps standing and the steps taking its answer."""
    folder = RunFolder(run).require()
    cfg = folder.load_config()
    saved = folder.evaluation()
    env = make_raw_env(cfg.env_id, cfg.env_config, sim=cfg.eval_sim)
    policy = folder.policy(cfg)
    weights = env.unwrapped.config
    index = env_action_index(env)
    episodes = []
    try:
        for ep in range(saved["episodes"]):
            sums: dict[str, float] = {}
            total = 0.0
            act = policy
            if teacher is not None:
                sums.update(steps=0, stopped_steps=0, agree_stopped=0, agree_moving=0)

                def act(obs, sums=sums):
                    action = policy(obs)
                    stopped = float(env.unwrapped.vehicle.speed) < STOPPED
                    agree = index[teacher(Scene.from_env(env))[0]] == action
                    sums["steps"] += 1
                    sums["stopped_steps"] += stopped
                    sums["agree_stopped" if stopped else "agree_moving"] += agree
                    return action
            for _, r, _, _, info in episode_steps(env, act, saved["eval_seed"] + ep):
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
    ap.add_argument("--teacher", help="also count the steps standing and those taking this "
                    "backend's answer: lookahead-<style> or rules-<style>")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    teacher = teacher_of(args.teacher) if args.teacher else None
    out = {}
    for cell in args.cells.split(","):
        runs = sorted(p for p in (args.grid / "cells").glob(f"{cell}__seed*")
                      if RunFolder(p).is_finished())
        if not runs:
            sys.exit(f"reward_terms: no released run of cell {cell!r} under {args.grid}/cells; "
                     "name a cell with model.zip and eval.json")
        per_run = [run_terms(r, teacher) for r in runs]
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
        if teacher is not None:
            steps = sum(e["steps"] for e in pooled)
            stopped = sum(e["stopped_steps"] for e in pooled)
            out[cell]["teacher"] = {
                "name": args.teacher, "steps": steps, "stopped_share": round(stopped / steps, 3),
                "agreement_stopped": (round(sum(e["agree_stopped"] for e in pooled) / stopped, 3)
                                      if stopped else None),
                "agreement_moving": (round(sum(e["agree_moving"] for e in pooled)
                                           / (steps - stopped), 3) if steps > stopped else None),
            }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    for cell, v in out.items():
        terms = "  ".join(f"{k} {x}" for k, x in v["mean_per_episode"].items())
        print(f"{cell:22s} runs {v['runs']} episodes {v['episodes']}  {terms}  "
              f"(return drift from eval.json {v['max_return_drift']:.2g})")
        if "teacher" in v:
            t = v["teacher"]
            print(f"{'':22s} {t['name']}: {t['steps']} steps, standing {t['stopped_share']}, "
                  f"takes its answer {t['agreement_stopped']} standing, "
                  f"{t['agreement_moving']} moving")


if __name__ == "__main__":
    main()
