"""The highway-env environments: ``make_raw_env`` and the ids it knows."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway envs)

from offline_llmrl.errors import OfflineLLMRLError

gym.register_envs(highway_env)


class EnvError(OfflineLLMRLError):
    """An env id or config that highway-env cannot make."""


def env_ids() -> list[str]:
    return sorted(k for k in gym.registry if k.startswith(("highway", "merge", "roundabout")))


def make_raw_env(env_id: str, config: dict[str, Any] | None = None,
                 render_mode: str | None = None) -> gym.Env:
    if env_id not in gym.registry:
        raise EnvError(f"unknown env {env_id!r}; choose one of {', '.join(env_ids())}")
    return gym.make(env_id, config=dict(config or {}), render_mode=render_mode)


def episode_steps(env: gym.Env, policy: Callable[[Any], int], seed: int | None = None
                  ) -> Iterator[tuple[int, float, bool, bool, dict[str, Any]]]:
    """One seeded episode of ``policy(obs) -> action``, step by step.

    Yields ``(action, reward, terminated, truncated, info)`` after each step; the policy is
    called with the env in the state it acts in, so it may read ``env.unwrapped`` too.
    """
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        action = int(policy(obs))
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        yield action, float(reward), bool(terminated), bool(truncated), info
