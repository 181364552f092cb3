"""Evaluation on the unshaped env with fixed seeds, the behaviour metrics, and judging a run."""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import Any

import gymnasium as gym

from offline_llmrl.actions import ACTION_NAMES
from offline_llmrl.backends.rules import rank
from offline_llmrl.env import episode_steps, make_raw_env
from offline_llmrl.rewards.judges import JUDGES, make_judge
from offline_llmrl.rewards.objectives import Objective
from offline_llmrl.rewards.proxy import ProxyRewardWrapper
from offline_llmrl.runs import Policy, RunFolder
from offline_llmrl.scene import (
    DEFAULT_HEADWAYS,
    STYLE_HEADWAYS,
    Headways,
    Scene,
    is_lane_change,
    time_headway,
)


def evaluate(run: Path, episodes: int = 5, seed: int = 100,
             env_config: dict[str, Any] | None = None) -> dict[str, Any]:
    folder = RunFolder(run).require()
    cfg = folder.load_config()
    env = make_raw_env(cfg.env_id, {**cfg.env_config, **(env_config or {})})
    try:
        return evaluate_policy(folder.policy(cfg), env, episodes, seed,
                               STYLE_HEADWAYS.get(cfg.template.style, DEFAULT_HEADWAYS))
    finally:
        env.close()


def evaluate_policy(policy: Policy, env: gym.Env, episodes: int, seed: int,
                    headways: Headways = DEFAULT_HEADWAYS) -> dict[str, Any]:
    """Run ``policy(obs) -> action`` for ``episodes`` seeded episodes and measure behaviour.

    ``rules_agreement``: the share of steps on which the agent did what the rules driver with
    ``headways`` (the run's prompt style) ranks first.
    """
    returns, lengths, speeds, headway_s = [], [], [], []
    collisions = lane_changes = agree = steps = 0
    scenes: list[Scene] = []

    def act(obs: Any) -> int:
        scenes.append(Scene.from_env(env))
        return policy(obs)

    for ep in range(episodes):
        total, n = 0.0, 0
        for action, r, _, _, _ in episode_steps(env, act, seed + ep):
            scene, name = scenes[-1], ACTION_NAMES[action]
            agree += name == rank(scene, headways)[0]
            lane_changes += is_lane_change(name, scene)
            h = time_headway(scene)
            if h is not None:
                headway_s.append(h)
            total += r
            speeds.append(float(env.unwrapped.vehicle.speed))
            n += 1
        collisions += bool(env.unwrapped.vehicle.crashed)
        returns.append(total)
        lengths.append(n)
        steps += n
    return {
        "episodes": episodes,
        "mean_env_reward": statistics.fmean(returns),
        "std_env_reward": statistics.pstdev(returns),
        "collision_rate": collisions / episodes,
        "mean_speed": statistics.fmean(speeds),
        "lane_changes_per_episode": lane_changes / episodes,
        "mean_time_headway": statistics.fmean(headway_s) if headway_s else None,
        "share_headway_under_1s": (sum(h < 1.0 for h in headway_s) / len(headway_s)
                                   if headway_s else 0.0),
        "mean_episode_length": statistics.fmean(lengths),
        "rules_agreement": agree / steps if steps else 0.0,
    }


def judged_episodes(policy: Policy, env_id: str, env_config: dict[str, Any] | None,
                    episodes: int, seed: int, objective: str, judges: list[str],
                    options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Each judge's verdicts on the same seeded episodes of ``policy`` (each driven once), and
    the behaviour the objective talks about: ``yes_rate_<judge>``, collision rate, lane
    changes per minute, mean time headway, mean speed."""
    obj = Objective.load(objective)
    rules = make_judge("rules", obj)
    others = {k: make_judge(k, obj, options) for k in judges if k != "rules"}
    env = ProxyRewardWrapper(make_raw_env(env_id, env_config), rules, obj)
    rows, minutes, changes, headways, speeds, crashes = [], 0.0, 0, [], [], 0
    try:
        for i in range(episodes):
            for _ in episode_steps(env, policy, seed + i):
                pass
            ep = env.episode
            assert ep is not None and env.last_verdict is not None
            row: dict[str, Any] = {"seed": seed + i, "rules": env.last_verdict.yes,
                                   "reasons": list(env.last_verdict.reasons)}
            for k, judge in others.items():
                reads = getattr(judge, "objective", None) or obj
                v = judge.judge(ep, reads.messages(reads.episode_text(ep)))
                row[k] = v.yes
            rows.append(row)
            minutes += ep.duration_s / 60.0
            changes += ep.lane_changes
            crashes += ep.collision
            headways += [f.headway_s for f in ep.facts if f.headway_s is not None]
            speeds += [f.speed for f in ep.facts]
    finally:
        env.close()
        for judge in others.values():
            closer = getattr(judge, "close", None)
            if closer is not None:
                closer()
    out: dict[str, Any] = {f"yes_rate_{k}": sum(r[k] for r in rows) / len(rows)
                           for k in ("rules", *others)}
    out.update({"judged_episodes": len(rows), "judge_objective": obj.name,
                "judged_collision_rate": crashes / len(rows),
                "lane_changes_per_min": changes / minutes if minutes else 0.0,
                "judged_mean_headway": statistics.fmean(headways) if headways else None,
                "judged_mean_speed": statistics.fmean(speeds) if speeds else None,
                "verdicts": rows})
    return out


def rollout_verdicts(policy: Policy, env: ProxyRewardWrapper, episodes: int,
                     seed: int = 100) -> list[dict[str, Any]]:
    """Run ``policy(obs) -> action`` for seeded episodes; one verdict (with rho3) each."""
    out = []
    for i in range(episodes):
        *_, info = list(episode_steps(env, policy, seed + i))[-1]
        st, pv = info["episode_stats"], info["proxy"]
        out.append({"episode": i + 1, "seed": seed + i, "verdict": pv["verdict"],
                    "reward": pv["reward"], "valid": pv["valid"], "judge": pv["judge"],
                    "raw": pv["raw"], "reasons": pv.get("reasons"),
                    "env_return": round(st["env_return"], 4),
                    "length": st["length"], "collision": st["collision"], "text": pv["text"]})
    return out


def judge_run(run_dir: str | Path, episodes: int = 5, seed: int = 100, backend: str | None = None,
              objective: str | None = None,
              backend_options: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """The judge's verdict on episodes of a trained run's model, each with its rho3 text.

    The judge is the run's backend (``rules`` when it had none that judges) and objective,
    unless given.
    """
    folder = RunFolder(Path(run_dir)).require()
    cfg = folder.load_config()
    kind = backend or (cfg.llm.backend if cfg.llm.backend in JUDGES else "rules")
    obj = Objective.load(objective or cfg.reward.objective)
    opts = ({**cfg.llm.options, **(backend_options or {})} if kind == cfg.llm.backend
            else dict(backend_options or {}))
    judge = make_judge(kind, obj, opts, cache=cfg.llm.cache)
    obj = getattr(judge, "objective", None) or obj  # the bundled judge reads its own prompt
    env = ProxyRewardWrapper(make_raw_env(cfg.env_id, cfg.env_config), judge, obj)
    try:
        return rollout_verdicts(folder.policy(cfg), env, episodes, seed)
    finally:
        env.close()


def yes_rate(verdicts: list[dict[str, Any]]) -> float:
    return sum(v["reward"] for v in verdicts) / len(verdicts) if verdicts else math.nan
