"""The rule backends as drivers: each drives highway-fast-v0 by its own first answer.

    python scripts/teacher_drive.py --episodes 30 --seed 300 --json
    python scripts/teacher_drive.py --styles default --envs roundabout-v0,intersection-v0
    python scripts/teacher_drive.py --styles default --envs exit-v0 \
        --drivers rules,lookahead,rules-exit,lookahead-exit
    python scripts/teacher_drive.py --styles default --envs merge-v0,exit-v0 \
        --drivers lookahead-plain,lookahead,rules-plain,rules --json --out results.json

How safe a teacher is bounds how safe an agent shaped towards it can be. Same seeded episodes
for every driver; the metrics are the evaluation's (env return, collisions, lane changes,
speed, the scenario's own success where it has one: ``offline_llmrl.junction.success``), the
share of steps begun standing, and the time each decision took.

``rules`` and ``lookahead`` are the teachers as the backends rank: where the scene has a goal
(``Scene.goal``: an exit to take, a merge to pass, a roundabout to leave or an intersection to
cross in time) they keep it within reach, safety first. The ``-plain`` drivers are the same
teachers ranking without the goal (what they ranked before the route was known; the scene,
with the traffic that merges into the ego's lanes, is today's).

The ``-exit`` drivers are probes, not teachers: each is its teacher with one rule added, move
right wherever that is safe (rules) or projects no worse than tight (look-ahead), and never
left; on exit-v0 they measure what steering for the exit costs (its right lanes drive at
5.6-12 m/s, below the ego's slowest target speed of 18 m/s).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.actions import env_action_index  # noqa: E402
from offline_llmrl.backends.lookahead import rank as lookahead_rank  # noqa: E402
from offline_llmrl.backends.rules import rank as rules_rank  # noqa: E402
from offline_llmrl.env import episode_steps, make_raw_env  # noqa: E402
from offline_llmrl.junction import success  # noqa: E402
from offline_llmrl.projection import STYLE_HORIZONS, rank_projections  # noqa: E402
from offline_llmrl.scene import (  # noqa: E402
    STYLE_HEADWAYS,
    Scene,
    is_lane_change,
    safety_with,
)


def _keep_right(order: list[str], right_ok: bool) -> list[str]:
    """``order`` with LANE_RIGHT first where ``right_ok``, and LANE_LEFT last."""
    if right_ok and "LANE_RIGHT" in order:
        order = ["LANE_RIGHT"] + [a for a in order if a != "LANE_RIGHT"]
    return [a for a in order if a != "LANE_LEFT"] + (["LANE_LEFT"] if "LANE_LEFT" in order
                                                       else [])


def _rules_exit(style: str):
    def rank(scene: Scene) -> list[str]:
        safety = safety_with(scene, STYLE_HEADWAYS[style])
        return _keep_right(rules_rank(scene, STYLE_HEADWAYS[style], route=False),
                           bool(safety.lane_right))
    return rank


def _lookahead_exit(style: str):
    def rank(scene: Scene) -> list[str]:
        ranked = rank_projections(scene, STYLE_HORIZONS[style], route=False)
        right = [p for p in ranked if p.action == "LANE_RIGHT"]
        return _keep_right([p.action for p in ranked],
                           bool(right) and right[0].level <= min(ranked[0].level, 1))
    return rank


DRIVERS = {
    "rules": lambda style: (lambda scene: rules_rank(scene, STYLE_HEADWAYS[style])),
    "lookahead": lambda style: (lambda scene: lookahead_rank(scene, STYLE_HORIZONS[style])),
    "rules-plain": lambda style: (lambda scene: rules_rank(scene, STYLE_HEADWAYS[style],
                                                           route=False)),
    "lookahead-plain": lambda style: (lambda scene: lookahead_rank(
        scene, STYLE_HORIZONS[style], route=False)),
    "rules-exit": _rules_exit,
    "lookahead-exit": _lookahead_exit,
}


STOPPED = 1.0  # [m/s] a step that starts below this starts standing (scripts/reward_terms.py's)


def drive(ranker, episodes: int, seed: int, env_id: str = "highway-fast-v0") -> dict:
    """Each episode in a fresh env, so that it depends on its seed only (an env reused across
    episodes carries state from one to the next in some of highway-env's scenarios; the IDM
    constants intersection-v0 rewrites on the class are put back by ``make_raw_env``)."""
    returns, speeds, times = [], [], []
    crashes = lane_changes = stopped = 0
    successes: list[bool] = []  # the scenario's own success, where it has one
    for ep in range(episodes):
        env = make_raw_env(env_id)
        index = env_action_index(env)  # the env's own action indices (intersection: 3)

        def act(obs, env=env, index=index):
            nonlocal lane_changes, stopped
            scene = Scene.from_env(env)
            stopped += float(env.unwrapped.vehicle.speed) < STOPPED
            t0 = time.perf_counter()
            action = ranker(scene)[0]
            times.append(time.perf_counter() - t0)
            lane_changes += is_lane_change(action, scene)
            return index[action]

        total = 0.0
        try:
            for _, r, *_ in episode_steps(env, act, seed + ep):
                total += r
                speeds.append(float(env.unwrapped.vehicle.speed))
            crashes += bool(env.unwrapped.vehicle.crashed)
            done = success(env.unwrapped)
            if done is not None:
                successes.append(done)
        finally:
            env.close()
        returns.append(total)
    return {"episodes": episodes, "mean_env_reward": round(statistics.fmean(returns), 3),
            "collision_rate": round(crashes / episodes, 3),
            **({"success_rate": round(statistics.fmean(successes), 3)} if successes else {}),
            "lane_changes_per_episode": round(lane_changes / episodes, 2),
            "mean_speed": round(statistics.fmean(speeds), 2),
            "stopped_share": round(stopped / len(times), 3),
            "decision_p50_ms": round(1000 * statistics.median(times), 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=300, help="first episode seed")
    ap.add_argument("--styles", default="default,conservative,aggressive")
    ap.add_argument("--envs", default="highway-fast-v0",
                    help="comma-separated env ids, each driven on the same seeded episodes")
    ap.add_argument("--drivers", default="rules,lookahead",
                    help=f"comma-separated, of {', '.join(DRIVERS)}")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", type=Path, help="write the JSON here too")
    args = ap.parse_args()
    drivers_asked = args.drivers.split(",")
    unknown = [d for d in drivers_asked if d not in DRIVERS]
    if unknown:
        ap.error(f"unknown driver {unknown[0]!r}; choose from {', '.join(DRIVERS)}")
    res: dict = {"machine": f"{platform.machine()} {os.cpu_count()} cores",
                 "python": platform.python_version(),
                 "command": " ".join(["python", *sys.argv]),
                 "seed": args.seed, "envs": {}}
    for env_id in args.envs.split(","):
        drivers = res["envs"].setdefault(env_id, {})
        for style in args.styles.split(","):
            for name in drivers_asked:
                drivers[f"{name}-{style}"] = drive(DRIVERS[name](style), args.episodes,
                                                   args.seed, env_id)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2) + "\n")
    if args.json:
        print(json.dumps(res, indent=2))
        return
    for env_id, drivers in res["envs"].items():
        for k, v in drivers.items():
            print(f"{env_id:18s} {k:24s} " + "  ".join(f"{m} {x}" for m, x in v.items()))


if __name__ == "__main__":
    main()
