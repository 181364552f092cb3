"""Evaluation on the unshaped env with fixed seeds, and the behaviour metrics."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

from offline_llmrl.actions import ACTION_NAMES
from offline_llmrl.backends.rules import rank
from offline_llmrl.env import make_raw_env
from offline_llmrl.scene import Scene
from offline_llmrl.train import ALGOS, load_run


def evaluate(run: Path, episodes: int = 5, seed: int = 100,
             env_config: dict[str, Any] | None = None) -> dict[str, Any]:
    cfg, model_file = load_run(run)
    model = ALGOS[cfg.algo].load(model_file, device="cpu")
    env = make_raw_env(cfg.env_id, {**cfg.env_config, **(env_config or {})})
    try:
        return evaluate_policy(lambda obs: int(model.predict(obs, deterministic=True)[0]),
                               env, episodes, seed)
    finally:
        env.close()


def evaluate_policy(policy, env, episodes: int, seed: int) -> dict[str, Any]:
    """Run ``policy(obs) -> action`` for ``episodes`` seeded episodes and measure behaviour."""
    returns, lengths, speeds, headways = [], [], [], []
    collisions = lane_changes = agree = steps = 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, done, n = 0.0, False, 0
        while not done:
            scene = Scene.from_env(env)
            action = policy(obs)
            name = ACTION_NAMES[action]
            agree += name == rank(scene)[0]
            # a lane change at the road's edge does nothing: count only available ones
            lane_changes += name in ("LANE_LEFT", "LANE_RIGHT") and name in scene.available_actions
            lead = scene.current.ahead
            if lead is not None and scene.ego.speed > 0.1:
                headways.append(lead.distance / scene.ego.speed)
            obs, r, term, trunc, info = env.step(action)
            total += float(r)
            speeds.append(float(env.unwrapped.vehicle.speed))
            n += 1
            done = term or trunc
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
        "mean_time_headway": statistics.fmean(headways) if headways else None,
        "share_headway_under_1s": (sum(h < 1.0 for h in headways) / len(headways)
                                   if headways else 0.0),
        "mean_episode_length": statistics.fmean(lengths),
        "llm_agreement": agree / steps if steps else 0.0,
    }
