"""The highway-env environments: ``make_raw_env``, on either simulator, of the settings
``env_settings.check_settings`` lets through, and the ids it knows."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym

from offline_llmrl.actions import ACTIONS
from offline_llmrl.env_settings import (
    IDM_DEFAULTS,
    EnvError,
    check_settings,
    default_config,
    env_ids,
    highway_env_registered,
    refused,
)
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.fastsim import DEFAULT_SIM, SimError, make_envpool_env

__all__ = ["EnvError", "check_settings", "default_config", "env_ids", "episode_steps",
           "make_raw_env", "restore_vehicle_defaults"]


def restore_vehicle_defaults() -> None:
    """highway-env's own IDM values on ``IDMVehicle``, as an intersection env leaves them."""
    highway_env_registered()
    from highway_env.vehicle.behavior import IDMVehicle

    for k, v in IDM_DEFAULTS.items():
        setattr(IDMVehicle, k, v)


def _made(env_id: str, config: dict[str, Any], make: Callable[[dict[str, Any]], gym.Env],
          who: str) -> gym.Env:
    """``make(config)``; what the simulator raises on values the check let through is one
    ``EnvError`` line naming the key (``env_settings.refused``)."""
    try:
        return make(config)
    except OfflineLLMRLError:
        raise
    except Exception as e:
        if not config:  # highway-env's own settings: not the user's to fix
            raise
        raise refused(env_id, config, e, lambda c: make(c).close(), who) from None


def make_raw_env(env_id: str, config: dict[str, Any] | None = None,
                 render_mode: str | None = None, sim: str = DEFAULT_SIM,
                 seed: int | None = None) -> gym.Env:
    """``env_id`` with ``config`` on ``sim``: highway-env's own env (the reference), or
    EnvPool's C++ port of it (``fastsim``; seeded with ``seed`` when it is made); refused
    where the scene cannot read it."""
    config = check_settings(env_id, config, sim)
    if sim == "envpool":
        if render_mode is not None:
            raise SimError("EnvPool's envs do not render here; record videos with "
                           "--sim highway-env")
        return _made(env_id, config, lambda c: make_envpool_env(env_id, c, seed), "EnvPool")
    from highway_env.envs.intersection_env import IntersectionEnv

    def make(c: dict[str, Any]) -> gym.Env:
        with warnings.catch_warnings():
            # gymnasium's "environment merge-v0 is out of date" on every older id the user
            # chose: a line on stderr before any answer, and before a one-line error
            warnings.filterwarnings("ignore", message=".*is out of date",
                                    category=DeprecationWarning)
            return gym.make(env_id, config=c, render_mode=render_mode)

    env = _made(env_id, config, make, "highway-env")
    if not isinstance(env.unwrapped, IntersectionEnv):
        restore_vehicle_defaults()
    actions = getattr(env.unwrapped.action_type, "actions", None)
    if not isinstance(actions, dict) or not set(actions.values()) <= set(ACTIONS):
        space = env.action_space
        env.close()
        what = (f"continuous actions ({space})" if isinstance(space, gym.spaces.Box)
                else f"{actions or space}")
        raise EnvError(f"{env_id} acts with {what}, not highway-env's discrete meta-actions "
                       f"that the scene, the prompts and the rewards read; choose one of "
                       f"{', '.join(env_ids())}")
    return env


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
