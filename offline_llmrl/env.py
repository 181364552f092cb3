"""The highway-env environments: ``make_raw_env`` and the ids it knows."""

from __future__ import annotations

import difflib
import functools
import math
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator

from offline_llmrl.actions import ACTIONS
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.fastsim import DEFAULT_SIM, SimError, check_sim, make_envpool_env

# intersection-v0 and -v1 set these on the class of their other vehicles (IDMVehicle) at every
# reset, so every env made after one in the same process would drive its traffic with the
# intersection's gaps and accelerations; each other env is made with highway-env's own values
_IDM_DEFAULTS: dict[str, Any] = {}


@functools.cache
def _highway_env() -> None:
    """highway-env imported and its envs registered, the first time an env is asked for.

    Its import (matplotlib's pyplot with it) is most of a CLI call's start-up, which a call
    that stops at a bad argument, or never makes an env, need not pay.
    """
    import highway_env
    from highway_env.vehicle.behavior import IDMVehicle

    gym.register_envs(highway_env)
    _IDM_DEFAULTS.update({k: v for k, v in vars(IDMVehicle).items() if k.isupper()})


def restore_vehicle_defaults() -> None:
    """highway-env's own IDM values on ``IDMVehicle``, as an intersection env leaves them."""
    _highway_env()
    from highway_env.vehicle.behavior import IDMVehicle

    for k, v in _IDM_DEFAULTS.items():
        setattr(IDMVehicle, k, v)


class EnvError(OfflineLLMRLError):
    """An env id or config that highway-env cannot make."""


def env_ids() -> list[str]:
    """highway-env's envs that act with discrete meta-actions (their default config says so):
    the ones the scene, the prompts and the rewards read."""
    _highway_env()
    out = []
    for k in sorted(gym.registry):
        spec = gym.registry[k]
        if not str(spec.entry_point).startswith("highway_env."):
            continue
        try:
            action = default_config(k).get("action", {})
        except Exception:  # noqa: BLE001 - an env whose config cannot be read is not offered
            continue
        if action.get("type") == "DiscreteMetaAction":
            out.append(k)
    return out


def default_config(env_id: str) -> dict[str, Any]:
    """highway-env's own settings of ``env_id``: every key a ``--config`` may set."""
    _highway_env()
    return load_env_creator(gym.spec(env_id).entry_point).default_config()


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, (int, float)):
        return "a number"
    return {str: "a string", list: "a list", dict: "a mapping"}.get(type(value), "")


# (lowest, highest, whole number) of highway-env's numeric settings; None: no bound
RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "lanes_count": (1, 10, True),
    "vehicles_count": (0, 500, True),
    "controlled_vehicles": (1, 10, True),
    "duration": (1, 100_000, False),
    "vehicles_density": (0.01, 10.0, False),
    "ego_spacing": (0.01, 100.0, False),
    "simulation_frequency": (1, 1000, True),
    "policy_frequency": (1, 1000, True),
    "initial_lane_id": (0, 9, True),
    "screen_width": (1, 10_000, True),
    "screen_height": (1, 10_000, True),
    "scaling": (0.01, 1000.0, False),
    "collision_reward": (-100.0, 100.0, False),
    "right_lane_reward": (-100.0, 100.0, False),
    "high_speed_reward": (-100.0, 100.0, False),
    "lane_change_reward": (-100.0, 100.0, False),
    "merging_speed_reward": (-100.0, 100.0, False),
    "arrived_reward": (-100.0, 100.0, False),
}
_YAML_NUMBER = "; YAML reads a number without a dot (1e9) as a string: write 1.0e+9"


def _reads_as_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _in_range(env_id: str, key: str, value: Any) -> None:
    lo, hi, whole = RANGES[key]
    ok = (not whole or float(value).is_integer()) and (lo is None or value >= lo) \
        and (hi is None or value <= hi)
    if not ok:
        kind = "a whole number" if whole else "a number"
        raise EnvError(f"{env_id} config {key}={value!r} is not allowed; {key} must be {kind} "
                       f"from {lo} to {hi}")


def check_config(env_id: str, config: dict[str, Any]) -> None:
    """Every key is one of the env's own, with a value of its default's kind and in a sane range.

    highway-env drops an unknown key without a word, so a typo would train on the default road,
    and takes ``duration: 0`` or ``vehicles_count: -5`` as they are.
    """
    defaults = default_config(env_id)
    for key, value in config.items():
        if key not in defaults:
            near = difflib.get_close_matches(str(key), defaults, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise EnvError(f"{env_id} has no config key {key!r}{hint}")
        want, got = _kind(defaults[key]), _kind(value)
        numeric = want == "a number" or (key in RANGES and defaults[key] is None)
        if isinstance(value, str) and numeric and _reads_as_number(value):
            raise EnvError(f"{env_id} config {key}: expected a number (default "
                           f"{defaults[key]!r}), got the string {value!r}{_YAML_NUMBER}")
        if defaults[key] is not None and want and got != want:
            raise EnvError(f"{env_id} config {key}: expected {want} (default "
                           f"{defaults[key]!r}), got {value!r}")
        if got == "a number" and not math.isfinite(value):
            raise EnvError(f"{env_id} config {key}: expected a finite number, got {value!r}")
        if got == "a number" and key in RANGES:
            _in_range(env_id, key, value)
        if key == "lanes_count" and env_id.startswith("exit") and value < 2:
            raise EnvError(f"{env_id} config lanes_count={value!r} is not allowed; the exit road "
                           "needs at least 2 lanes (highway-env places its traffic in the lanes "
                           "beside lane 0, and one lane gives it none)")
        if key == "reward_speed_range" and not (
                len(value) == 2 and all(_kind(v) == "a number" for v in value)
                and value[0] < value[1]):
            raise EnvError(f"{env_id} config reward_speed_range={value!r} is not allowed; it "
                           "must be [low, high] in m/s with low below high")


def make_raw_env(env_id: str, config: dict[str, Any] | None = None,
                 render_mode: str | None = None, sim: str = DEFAULT_SIM,
                 seed: int | None = None) -> gym.Env:
    """``env_id`` with ``config`` on ``sim``: highway-env's own env (the reference), or
    EnvPool's C++ port of it (``fastsim``; seeded with ``seed`` when it is made); refused
    where the scene cannot read it."""
    check_sim(sim)
    _highway_env()
    from highway_env.envs.intersection_env import IntersectionEnv

    if env_id not in gym.registry:
        raise EnvError(f"unknown env {env_id!r}; choose one of {', '.join(env_ids())}")
    config = dict(config or {})
    check_config(env_id, config)
    if sim == "envpool":
        if render_mode is not None:
            raise SimError("EnvPool's envs do not render here; record videos with "
                           "--sim highway-env")
        return make_envpool_env(env_id, config, seed)
    with warnings.catch_warnings():
        # gymnasium's "environment merge-v0 is out of date" on every older id the user chose:
        # a line on stderr before any answer, and before a one-line error
        warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        env = gym.make(env_id, config=config, render_mode=render_mode)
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
