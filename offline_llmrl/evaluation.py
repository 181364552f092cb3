"""Evaluation on the unshaped env with fixed seeds, the behaviour metrics, and judging a run.

The evaluation protocol, in one place: ``offline_llmrl.evaluate`` (the API), ``evaluate_run``
(a run folder), the ``evaluate`` command and every grid play ``EVAL_EPISODES`` episodes,
episode ``i`` reset with seed ``EVAL_SEED + i``. A training run resets its env with its own
seed once (env ``k`` of ``n_envs``: seed + k) and draws every later episode from that env's
random stream, so its seeds stay far below ``EVAL_SEED``; a run or grid whose training seeds
fall in the evaluation range is refused (``check_held_out``).
``eval.json`` keeps every episode (``per_episode``), so any statistic can be recomputed.
The env played is highway-env's (or EnvPool's port), unshaped; ``offline_llmrl.evaluate`` also
plays one under wrappers of your own (``check_protocol_env``), by the same protocol.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import Any

import gymnasium as gym

from offline_llmrl.actions import env_actions
from offline_llmrl.backends.rules import rank
from offline_llmrl.env import episode_steps, make_raw_env
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.junction import success as scenario_success
from offline_llmrl.rewards.judges import JUDGES, make_judge
from offline_llmrl.rewards.objectives import Objective
from offline_llmrl.rewards.proxy import ProxyRewardWrapper
from offline_llmrl.rewards.shaping import LLMRewardWrapper
from offline_llmrl.runs import Policy, RunFolder
from offline_llmrl.scene import (
    DEFAULT_HEADWAYS,
    STYLE_HEADWAYS,
    Headways,
    Scene,
    is_lane_change,
    time_headway,
)

__all__ = ["EVAL_EPISODES", "EVAL_SEED", "EvalError", "check_held_out", "check_protocol_env",
           "compare_evaluations",
           "eval_seeds", "evaluate_policy", "evaluate_run", "judge_run", "judged_episodes",
           "missing_figures", "rollout_verdicts", "yes_rate"]

EVAL_SEED = 10_000  # seed of the first evaluation episode; training seeds stay below it
EVAL_EPISODES = 50  # evaluation episodes per run (the paper's 5: --episodes 5)


class EvalError(OfflineLLMRLError):
    """An evaluation the protocol refuses: one that would replay a training run's own episodes,
    or an env it cannot play (``check_protocol_env``)."""


def eval_seeds(seed: int, episodes: int) -> str:
    """The evaluation seed range as text, ``10000-10049``."""
    return f"{seed}-{seed + episodes - 1}" if episodes > 1 else str(seed)


def check_held_out(train_seed: int, n_envs: int, seed: int, episodes: int,
                   what: str = "the run") -> None:
    """Refuse training seeds (``train_seed`` .. ``+ n_envs - 1``) inside the evaluation range
    ``seed`` .. ``seed + episodes - 1``: those episodes would not be held out."""
    lo, hi = train_seed, train_seed + max(1, n_envs) - 1
    if lo <= seed + episodes - 1 and seed <= hi:
        raise EvalError(f"the evaluation seeds {eval_seeds(seed, episodes)} include training seed "
                        f"{train_seed} of {what}; evaluate from another first seed or train on "
                        f"seeds below {seed - max(1, n_envs) + 1} (evaluation starts at "
                        f"EVAL_SEED = {EVAL_SEED}, above every training seed)")


def evaluate_run(run: Path, episodes: int = EVAL_EPISODES, seed: int = EVAL_SEED,
             env_config: dict[str, Any] | None = None) -> dict[str, Any]:
    folder = RunFolder(run).require()
    cfg = folder.load_config()
    check_held_out(cfg.seed, cfg.n_envs, seed, episodes, what=str(folder.path))
    env = make_raw_env(cfg.env_id, {**cfg.env_config, **(env_config or {})}, sim=cfg.eval_sim)
    try:
        return evaluate_policy(folder.policy(cfg), env, episodes, seed,
                               STYLE_HEADWAYS.get(cfg.template.style, DEFAULT_HEADWAYS))
    finally:
        env.close()


def check_protocol_env(env: gym.Env) -> None:
    """Refuse an env the protocol cannot play: one that is not highway-env's (or EnvPool's port
    of it), whose scene the metrics read, and one that pays the LLM-shaped reward, which is not
    the env reward the protocol measures. Wrappers of your own (of the observation, say) are
    fine: the policy sees what they return."""
    inner = env
    while isinstance(inner, gym.Wrapper):
        if isinstance(inner, (LLMRewardWrapper, ProxyRewardWrapper)):
            raise EvalError(f"{type(inner).__name__} pays the LLM-shaped reward; the protocol "
                            "plays the unshaped env: give its env id, or your env without the "
                            "shaping wrapper (make_env's env is for training)")
        inner = inner.env
    if not hasattr(env.unwrapped, "vehicle"):  # highway-env's (None before a reset), EnvPool's
        raise EvalError(f"{type(env.unwrapped).__name__} is not a highway-env env: the "
                        "protocol reads the ego vehicle and its road (give a highway-env env "
                        "under your own wrappers)")


def _mean(xs: list[float]) -> float | None:
    return statistics.fmean(xs) if xs else None


def evaluate_policy(policy: Policy, env: gym.Env, episodes: int, seed: int,
                    headways: Headways = DEFAULT_HEADWAYS) -> dict[str, Any]:
    """Run ``policy(obs) -> action`` for ``episodes`` seeded episodes and measure behaviour.

    ``rules_agreement``: the share of steps on which the agent did what the rules driver with
    ``headways`` (the run's prompt style) ranks first. ``per_episode``: one record per episode
    (its seed, return, crash, length, lane changes, mean speed, headway, agreement); the
    summary figures are those records pooled.
    """
    records: list[dict[str, Any]] = []
    speeds, headway_s = [], []
    agree = steps = 0
    names = env_actions(env)  # the env's own indices
    scenes: list[Scene] = []

    def act(obs: Any) -> int:
        scenes.append(Scene.from_env(env))
        return policy(obs)

    for ep in range(episodes):
        total, n, changes, ep_agree = 0.0, 0, 0, 0
        ep_speeds: list[float] = []
        ep_headways: list[float] = []
        for action, r, _, _, _ in episode_steps(env, act, seed + ep):
            scene, name = scenes[-1], names[action]
            ep_agree += name == rank(scene, headways)[0]
            changes += is_lane_change(name, scene)
            h = time_headway(scene)
            if h is not None:
                ep_headways.append(h)
            total += r
            ep_speeds.append(float(env.unwrapped.vehicle.speed))
            n += 1
        scenes.clear()
        records.append({
            "seed": seed + ep, "return": total, "crashed": bool(env.unwrapped.vehicle.crashed),
            "length": n, "lane_changes": changes, "mean_speed": _mean(ep_speeds),
            "mean_time_headway": _mean(ep_headways),
            "share_headway_under_1s": (sum(h < 1.0 for h in ep_headways) / len(ep_headways)
                                       if ep_headways else 0.0),
            "rules_agreement": ep_agree / n if n else 0.0})
        won = scenario_success(env.unwrapped)
        if won is not None:  # the scenario's own measure (merge passed, exit reached, ...)
            records[-1]["success"] = won
        speeds += ep_speeds
        headway_s += ep_headways
        agree += ep_agree
        steps += n
    returns = [r["return"] for r in records]
    scored = [r["success"] for r in records if "success" in r]
    extra = {"success_rate": sum(scored) / len(scored)} if scored else {}
    return {
        "episodes": episodes,
        "eval_seed": seed,
        "eval_seeds": eval_seeds(seed, episodes),
        "mean_env_reward": statistics.fmean(returns),
        "std_env_reward": statistics.pstdev(returns),
        "collision_rate": sum(r["crashed"] for r in records) / episodes,
        "mean_speed": statistics.fmean(speeds),
        "lane_changes_per_episode": sum(r["lane_changes"] for r in records) / episodes,
        "mean_time_headway": _mean(headway_s),
        "share_headway_under_1s": (sum(h < 1.0 for h in headway_s) / len(headway_s)
                                   if headway_s else 0.0),
        "mean_episode_length": statistics.fmean(r["length"] for r in records),
        "rules_agreement": agree / steps if steps else 0.0,
        **extra,
        "per_episode": records,
    }


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) \
            or not isinstance(b, (int, float)):
        return a == b
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9)


def missing_figures(saved: dict[str, Any], fresh: dict[str, Any]) -> list[str]:
    """The figures of ``fresh`` (summary keys, then per-episode fields) that a saved
    ``eval.json`` lacks: it was written by an older format and cannot be checked against."""
    out = [k for k in fresh if k not in saved]
    old, new = saved.get("per_episode") or [], fresh.get("per_episode") or []
    fields = sorted({f for r in new for f in r} - {f for r in old for f in r}) if old else []
    return out + [f"per_episode.{f}" for f in fields]


def compare_evaluations(saved: dict[str, Any], fresh: dict[str, Any]) -> list[str]:
    """Where ``fresh`` (an ``evaluate`` result) differs from a saved ``eval.json``: one line per
    figure (per-episode records by episode). A saved file lacking figures the current format
    has is one line first naming them: an older format, which checks nothing of those."""
    out = []
    missing = missing_figures(saved, fresh)
    if missing:
        out.append(f"an eval.json of an older format: it lacks {', '.join(missing)}; evaluate "
                   "the run again to write the current format")
    for k, v in fresh.items():
        if k not in saved:
            continue
        if k == "per_episode":
            old = saved[k] or []
            if len(old) != len(v):
                out.append(f"per_episode: {len(old)} records, now {len(v)}")
                continue
            for i, (a, b) in enumerate(zip(old, v, strict=True)):
                bad = [f for f in b if f in a and not _same(a[f], b[f])]
                if bad:
                    out.append(f"episode {i} {bad[0]}: {a[bad[0]]!r}, now {b[bad[0]]!r}")
        elif not _same(saved[k], v):
            out.append(f"{k}: {saved[k]!r}, now {v!r}")
    return out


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
