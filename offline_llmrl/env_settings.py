"""The settings of highway-env's envs that a run may change (``--config``, ``env_config``),
checked once for both simulators before anything is made: ``check_settings``.

highway-env drops an unknown key without a word (a typo trains on the default road), takes
``duration: 0`` or ``vehicles_count: -5`` as they are, and fails on many other values with a
traceback deep inside (a lane id past the last lane, an observation type it lacks, a string
where a number goes), or allocates what it is told (an observation of 10**9 vehicles). EnvPool's
port fails on its own values (``simulation_frequency must be >= positive policy_frequency``).
``check_settings`` refuses each such value in one ``EnvError`` line that names the key, the
value and what is allowed:

- every key is one of the env's own, with a value of its default's kind, finite and in its
  range (``RULES``; the ``observation:`` and ``action:`` mappings by their type's own settings);
- the relations between keys hold: ``policy_frequency`` at most ``simulation_frequency``, a lane
  id below ``lanes_count``, speed ranges and target speeds in increasing order, the exit road of
  at least 2 lanes;
- with ``sim="envpool"``, EnvPool's port takes every setting (``fastsim.envpool_settings``).

What a simulator still refuses when the env is made becomes one line too (``refused``), naming
the key that fails on its own.
"""

from __future__ import annotations

import difflib
import functools
import inspect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator

from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.fastsim import DEFAULT_SIM, check_sim, envpool_settings

# intersection-v0 and -v1 set these on the class of their other vehicles (IDMVehicle) at every
# reset, so every env made after one in the same process would drive its traffic with the
# intersection's gaps and accelerations; each other env is made with highway-env's own values
IDM_DEFAULTS: dict[str, Any] = {}


class EnvError(OfflineLLMRLError):
    """An env id or config that highway-env cannot make."""


@functools.cache
def highway_env_registered() -> None:
    """highway-env imported and its envs registered, the first time an env is asked for.

    Its import (matplotlib's pyplot with it) is most of a CLI call's start-up, which a call
    that stops at a bad argument, or never makes an env, need not pay.
    """
    import highway_env
    from highway_env.vehicle.behavior import IDMVehicle

    gym.register_envs(highway_env)
    IDM_DEFAULTS.update({k: v for k, v in vars(IDMVehicle).items() if k.isupper()})


def _is_highway_env(env_id: str) -> bool:
    spec = gym.registry.get(env_id)
    return spec is not None and str(spec.entry_point).startswith("highway_env.")


def default_config(env_id: str) -> dict[str, Any]:
    """highway-env's own settings of ``env_id``: every key a ``--config`` may set."""
    highway_env_registered()
    return load_env_creator(gym.spec(env_id).entry_point).default_config()


def env_ids() -> list[str]:
    """highway-env's envs that act with discrete meta-actions (their default config says so):
    the ones the scene, the prompts and the rewards read."""
    highway_env_registered()
    out = []
    for k in sorted(gym.registry):
        if not _is_highway_env(k):
            continue
        try:
            action = default_config(k).get("action", {})
        except Exception:  # noqa: BLE001 - an env whose config cannot be read is not offered
            continue
        if action.get("type") == "DiscreteMetaAction":
            out.append(k)
    return out


def check_env_id(env_id: str) -> None:
    highway_env_registered()
    if not isinstance(env_id, str) or not _is_highway_env(env_id):
        raise EnvError(f"unknown env {env_id!r}; choose one of {', '.join(env_ids())}")


# --- the rules a value is held to ------------------------------------------------------------

def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: Any) -> bool:
    return _is_number(v) and math.isfinite(v)


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _refuse(env_id: str, path: str, value: Any, allowed: str) -> EnvError:
    return EnvError(f"{env_id} config {path}={_short(value)} is not allowed; {path} must be "
                    f"{allowed}")


@dataclass(frozen=True)
class Num:
    """A number from ``lo`` to ``hi`` (``lo_open``: above ``lo``); ``whole``: an integer;
    ``none``: null allowed (highway-env's "random" or "its own")."""

    lo: float
    hi: float
    whole: bool = False
    none: bool = False
    lo_open: bool = False
    note: str = ""

    def describe(self) -> str:
        kind = "a whole number" if self.whole else "a number"
        low = f"above {_fmt(self.lo)}" if self.lo_open else f"from {_fmt(self.lo)}"
        text = f"{kind} {low} to {_fmt(self.hi)}"
        if self.none and "null" not in self.note:
            text += " (or null)"
        return text + self.note

    def ok(self, v: Any) -> bool:
        if v is None:
            return self.none
        if not _finite(v) or (self.whole and not float(v).is_integer()):
            return False
        return (v > self.lo if self.lo_open else v >= self.lo) and v <= self.hi

    def check(self, env_id: str, path: str, v: Any) -> None:
        if not self.ok(v):
            raise _refuse(env_id, path, v, self.describe())


@dataclass(frozen=True)
class Flag:
    none: bool = False

    def check(self, env_id: str, path: str, v: Any) -> None:
        if not (isinstance(v, bool) or (v is None and self.none)):
            raise _refuse(env_id, path, v, "true or false" + (" (or null)" if self.none else ""))


@dataclass(frozen=True)
class OneOf:
    choices: tuple[Any, ...]

    def check(self, env_id: str, path: str, v: Any) -> None:
        if isinstance(v, bool) or v not in self.choices:
            names = ", ".join("null" if c is None else str(c) for c in self.choices)
            raise _refuse(env_id, path, v, f"one of {names}")


@dataclass(frozen=True)
class Numbers:
    """A list of ``n`` numbers (``n`` None: at least ``least``), each from ``lo`` to ``hi``;
    ``increasing``: each above the one before."""

    n: int | None
    lo: float = -math.inf
    hi: float = math.inf
    increasing: bool = False
    whole: bool = False
    least: int = 1
    none: bool = False
    what: str = ""

    def ok(self, v: Any) -> bool:
        if v is None:
            return self.none
        if not isinstance(v, (list, tuple)) or not all(_finite(x) for x in v):
            return False
        if (len(v) != self.n) if self.n is not None else len(v) < self.least:
            return False
        if self.whole and not all(float(x).is_integer() for x in v):
            return False
        if not all(self.lo <= x <= self.hi for x in v):
            return False
        return not self.increasing or all(a < b for a, b in zip(v, v[1:], strict=False))

    def check(self, env_id: str, path: str, v: Any) -> None:
        if not self.ok(v):
            raise _refuse(env_id, path, v, self.what)


class VehicleClass:
    """A dotted path to one of highway-env's vehicle classes (what traffic drives with)."""

    EXAMPLES = ("highway_env.vehicle.behavior.IDMVehicle",
                "highway_env.vehicle.behavior.AggressiveVehicle",
                "highway_env.vehicle.behavior.DefensiveVehicle",
                "highway_env.vehicle.behavior.LinearVehicle")

    def check(self, env_id: str, path: str, v: Any) -> None:
        from highway_env.vehicle.kinematics import Vehicle

        found = None
        if isinstance(v, str) and "." in v:
            import importlib

            module, _, name = v.rpartition(".")
            try:
                found = getattr(importlib.import_module(module), name, None)
            except Exception:  # noqa: BLE001 - any module that does not import names no class
                found = None
        if not (isinstance(found, type) and issubclass(found, Vehicle)):
            raise _refuse(env_id, path, v, "a vehicle class of highway-env, e.g. "
                          + ", ".join(self.EXAMPLES))


_REWARD = Num(-100.0, 100.0)
_LENGTH = Num(0, 10_000, lo_open=True, note=" [m]")
_SPEEDS = "[low, high] in m/s with low below high"
# highway-env's top-level settings: key -> rule (a key without one is held to its default's kind)
RULES: dict[str, Any] = {
    "lanes_count": Num(1, 10, whole=True),
    "vehicles_count": Num(0, 500, whole=True),
    "controlled_vehicles": Num(1, 10, whole=True),
    "duration": Num(1, 100_000, note=" [s]"),
    "vehicles_density": Num(0.01, 10.0),
    "ego_spacing": Num(0.01, 100.0),
    "simulation_frequency": Num(1, 1000, whole=True, note=" [Hz]"),
    "policy_frequency": Num(1, 1000, whole=True, note=" [Hz]"),
    "initial_lane_id": Num(0, 9, whole=True, none=True, note=" (null: a random lane)"),
    "screen_width": Num(1, 10_000, whole=True),
    "screen_height": Num(1, 10_000, whole=True),
    "scaling": Num(0.01, 1000.0),
    "centering_position": Numbers(2, 0.0, 1.0, what="[x, y], each a share of the screen "
                                  "from 0 to 1"),
    "collision_reward": _REWARD, "right_lane_reward": _REWARD, "high_speed_reward": _REWARD,
    "lane_change_reward": _REWARD, "merging_speed_reward": _REWARD, "arrived_reward": _REWARD,
    "goal_reward": _REWARD, "left_lane_reward": _REWARD, "left_lane_constraint": _REWARD,
    "reward_speed_range": Numbers(2, -100.0, 100.0, increasing=True, what=_SPEEDS),
    "before_merge_length": _LENGTH, "converge_merge_length": _LENGTH,
    "parallel_merge_length": _LENGTH,
    "after_merge_length": Num(90, 10_000, note=" [m] (the merge's end is 90 m before it)"),
    "roundabout_radius": Num(10, 500, note=" [m]"),
    "roundabout_lanes": Num(1, 5, whole=True),
    "incoming_vehicle_destination": Num(0, 2, whole=True, none=True,
                                        note=" (the exit it takes; null: a random one)"),
    "initial_vehicle_count": Num(0, 500, whole=True),
    "spawn_probability": Num(0.0, 1.0),
    "destination": OneOf((None, "o1", "o2", "o3")),
    "offscreen_rendering": Flag(none=True),
    "other_vehicles_type": VehicleClass(),
}
# where an env's own roads give a key another range
_ENV_RULES: dict[str, dict[str, Any]] = {
    "roundabout-generic": {"incoming_vehicle_destination": Num(
        0, 3, whole=True, none=True, note=" (the exit it takes; null: a random one)")},
}


def _rule(env_id: str, key: str) -> Any:
    for prefix, rules in _ENV_RULES.items():
        if env_id.startswith(prefix) and key in rules:
            return rules[key]
    return RULES.get(key)


# --- observation and action ------------------------------------------------------------------

KINEMATICS = ("presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h", "cos_d", "sin_d",
              "long_off", "lat_off", "ang_off")  # highway-env's Vehicle.to_dict
# the observation types an agent of one array (SB3's MlpPolicy) trains on: type -> features
OBSERVATIONS: dict[str, tuple[str, ...]] = {
    "Kinematics": KINEMATICS, "ExitObservation": KINEMATICS,
    "OccupancyGrid": (*KINEMATICS, "on_road"), "TimeToCollision": (), "LidarObservation": (),
    "GrayscaleObservation": (),
}
_CLASSES = {"Kinematics": "KinematicObservation", "OccupancyGrid": "OccupancyGridObservation",
            "TimeToCollision": "TimeToCollisionObservation"}
# highway-env's other observation types: what they give instead of one array
NOT_ONE_ARRAY = {
    "KinematicsGoal": "a dict of observation and goals", "AttributesObservation": "a dict",
    "MultiAgentObservation": "a tuple, one per vehicle", "TupleObservation": "a tuple",
    "DictObservation": "a dict", "LaneLidarObservation": "a lidar of the lane borders",
    "NavigationObservation": "a dict", "RelativeGoalObservation": "a dict",
}
MAX_GRID = 200  # cells along each axis of an occupancy grid
OBSERVATION_RULES: dict[str, Any] = {
    "vehicles_count": Num(1, 100, whole=True, note=" (rows of the observation, the ego's row first)"),
    "absolute": Flag(), "normalize": Flag(), "clip": Flag(), "see_behind": Flag(),
    "observe_intentions": Flag(), "include_obstacles": Flag(), "flatten": Flag(),
    "as_image": Flag(), "align_to_vehicle_axes": Flag(),
    "order": OneOf(("sorted", "shuffled")),
    "horizon": Num(1, 100, whole=True, note=" [s]"),
    "cells": Num(1, 1024, whole=True),
    "maximum_range": Num(0, 1000, lo_open=True, note=" [m]"),
    "grid_step": Numbers(2, 1e-3, 1000.0, none=True, what="[step_x, step_y] in m, each "
                         "above 0"),
    "observation_shape": Numbers(2, 1, 1000, whole=True, what="[width, height] in pixels, "
                                 "each a whole number from 1 to 1000"),
    "stack_size": Num(1, 16, whole=True),
    "weights": Numbers(3, what="three numbers, the weights of red, green and blue"),
    "scaling": Num(0.01, 1000.0, none=True),
    "centering_position": Numbers(2, 0.0, 1.0, none=True, what="[x, y], each a share of the "
                                  "screen from 0 to 1 (or null)"),
}
GRAYSCALE_NEEDS = ("observation_shape", "stack_size", "weights")
ACTION_RULES: dict[str, Any] = {
    "longitudinal": Flag(), "lateral": Flag(),
    "target_speeds": Numbers(None, 0.0, 40.0, increasing=True, least=2,
                             what="a list of at least 2 speeds in m/s, each from 0 to 40 "
                             "(highway-env's top speed) and above the one before"),
}
META = "DiscreteMetaAction"


def _takes(cls: type, stop: type) -> set[str]:
    """The keyword settings ``cls`` and the classes it derives from (up to ``stop``) take."""
    out: set[str] = set()
    for klass in cls.__mro__:
        if not (isinstance(klass, type) and issubclass(klass, stop)) or "__init__" not in vars(klass):
            continue
        out |= {p for p in inspect.signature(klass.__init__).parameters
                if p not in ("self", "env", "kwargs")}
    return out


def _observation_class(kind: str) -> type:
    from highway_env.envs.common import observation

    return getattr(observation, _CLASSES.get(kind, kind))


def _unknown(env_id: str, path: str, key: Any, known: set[str]) -> EnvError:
    near = difflib.get_close_matches(str(key), sorted(known), n=1)
    hint = f"did you mean {near[0]!r}? " if near else ""
    return EnvError(f"{env_id} config {path} has no setting {key!r}; {hint}its settings: "
                    f"{', '.join(sorted(known))}")


def _features(env_id: str, path: str, value: Any, allowed: tuple[str, ...]) -> None:
    if not (isinstance(value, list) and value and all(isinstance(f, str) for f in value)
            and set(value) <= set(allowed) and len(set(value)) == len(value)):
        raise _refuse(env_id, path, value, "a list of distinct features, at least one, from "
                      + ", ".join(allowed))


def _features_range(env_id: str, path: str, value: Any, allowed: tuple[str, ...]) -> None:
    pair = Numbers(2, increasing=True)
    if value is None:
        return
    if not (isinstance(value, dict) and all(k in allowed and pair.ok(v) for k, v in value.items())):
        raise _refuse(env_id, path, value, "a mapping of features to [low, high] with low below "
                      "high, e.g. {x: [-100, 100], vx: [-20, 20]}")


def _grid(env_id: str, obs: dict[str, Any]) -> None:
    from highway_env.envs.common.observation import OccupancyGridObservation as Grid

    size, step = obs.get("grid_size"), obs.get("grid_step")
    pair = Numbers(2, increasing=True)
    if size is not None and not (isinstance(size, (list, tuple)) and len(size) == 2
                                 and all(pair.ok(p) for p in size)):
        raise _refuse(env_id, "observation.grid_size", size, "[[min_x, max_x], [min_y, max_y]] "
                      "in m, each min below its max")
    size = size if size is not None else Grid.GRID_SIZE
    step = step if step is not None else Grid.GRID_STEP
    cells = [math.floor((hi - lo) / s) for (lo, hi), s in zip(size, step, strict=True)]
    if not all(1 <= c <= MAX_GRID for c in cells):
        raise EnvError(f"{env_id} config observation.grid_size={_short(size)} with grid_step="
                       f"{_short(step)} makes a grid of {cells[0]} x {cells[1]} cells; keep each "
                       f"side from 1 to {MAX_GRID} cells (a larger step or a smaller grid)")


def _check_observation(env_id: str, obs: dict[str, Any], default: dict[str, Any]) -> None:
    kind = obs.get("type")
    types = ", ".join(OBSERVATIONS)
    if kind is None:
        raise EnvError(f"{env_id} config observation needs a type: one of {types}")
    if not isinstance(kind, str):
        raise _refuse(env_id, "observation.type", kind, f"one of {types}")
    if kind in NOT_ONE_ARRAY:
        raise _refuse(env_id, "observation.type", kind, f"one of {types}: {kind} gives "
                      f"{NOT_ONE_ARRAY[kind]}, not the one array the agent's network reads")
    if kind not in OBSERVATIONS:
        raise _refuse(env_id, "observation.type", kind, f"one of highway-env's {types}")
    if kind == "ExitObservation" and default.get("type") != kind:
        raise _refuse(env_id, "observation.type", kind, f"one of {types} but ExitObservation, "
                      "which observes the exit lane of the exit envs only")
    from highway_env.envs.common.observation import ObservationType

    known = _takes(_observation_class(kind), ObservationType) | {"type"}
    if default.get("type") == kind:
        known |= set(default)
    for key, value in obs.items():
        path = f"observation.{key}"
        if key not in known:
            raise _unknown(env_id, "observation", key, known)
        if key == "features":
            _features(env_id, path, value, OBSERVATIONS[kind])
        elif key == "features_range":
            _features_range(env_id, path, value, OBSERVATIONS[kind] or KINEMATICS)
        elif key in OBSERVATION_RULES:
            OBSERVATION_RULES[key].check(env_id, path, value)
    if kind == "OccupancyGrid":
        _grid(env_id, obs)
    if kind == "GrayscaleObservation":
        missing = [k for k in GRAYSCALE_NEEDS if k not in obs]
        if missing:
            raise EnvError(f"{env_id} config observation: GrayscaleObservation needs "
                           f"{', '.join(missing)} (e.g. observation_shape: [84, 84], "
                           "stack_size: 4, weights: [0.2989, 0.587, 0.114])")


def _check_action(env_id: str, action: dict[str, Any], default: dict[str, Any]) -> None:
    kind = action.get("type")
    if kind != META:
        raise _refuse(env_id, "action.type", kind, f"{META}: the scene, the prompts and the "
                      "rewards read highway-env's discrete meta-actions (or leave action out)")
    from highway_env.envs.common.action import ActionType, DiscreteMetaAction

    known = _takes(DiscreteMetaAction, ActionType) | {"type"} | set(default)
    for key, value in action.items():
        if key not in known:
            raise _unknown(env_id, "action", key, known)
        if key in ACTION_RULES:
            ACTION_RULES[key].check(env_id, f"action.{key}", value)
    if not (action.get("longitudinal", True) or action.get("lateral", True)):
        raise EnvError(f"{env_id} config action: longitudinal and lateral are both false, "
                       "which leaves no action; set one of them true")


# --- one key, the relations, the whole check -------------------------------------------------

def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, (int, float)):
        return "a number"
    return {str: "a string", list: "a list", tuple: "a list", dict: "a mapping"}.get(
        type(value), "")


_YAML_NUMBER = "; YAML reads a number without a dot (1e9) as a string: write 1.0e+9"


def _reads_as_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _check_key(env_id: str, defaults: dict[str, Any], key: Any, value: Any) -> None:
    if key not in defaults:
        near = difflib.get_close_matches(str(key), defaults, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise EnvError(f"{env_id} has no config key {key!r}{hint}")
    default, rule = defaults[key], _rule(env_id, key)
    want, got = _kind(default), _kind(value)
    numeric = want == "a number" or isinstance(rule, Num)
    if isinstance(value, str) and numeric and _reads_as_number(value):
        raise EnvError(f"{env_id} config {key}: expected a number (default {default!r}), got "
                       f"the string {value!r}{_YAML_NUMBER}")
    none_ok = value is None and getattr(rule, "none", False)
    if default is not None and want and got != want and not none_ok \
            and not (value is None and isinstance(rule, OneOf) and None in rule.choices):
        raise EnvError(f"{env_id} config {key}: expected {want} (default {default!r}), got "
                       f"{_short(value)}")
    if got == "a number" and not math.isfinite(value):
        raise EnvError(f"{env_id} config {key}: expected a finite number, got {value!r}")
    if key == "observation":
        _check_observation(env_id, value, default)
    elif key == "action":
        _check_action(env_id, value, default)
    elif rule is not None:
        rule.check(env_id, key, value)
    if key == "lanes_count" and env_id.startswith("exit") and value < 2:
        raise EnvError(f"{env_id} config lanes_count={value!r} is not allowed; the exit road "
                       "needs at least 2 lanes (highway-env places its traffic in the lanes "
                       "beside lane 0, and one lane gives it none)")


def check_frequencies(env_id: str, config: dict[str, Any] | None = None) -> None:
    """highway-env simulates ``simulation_frequency // policy_frequency`` frames per step: a
    policy frequency above the simulation's moves nothing (no step, no crash); EnvPool's port
    refuses it."""
    merged = {**default_config(env_id), **(config or {})}
    sim, pol = merged.get("simulation_frequency"), merged.get("policy_frequency")
    if not all(_is_number(v) for v in (sim, pol)):
        return
    if pol > sim:
        raise EnvError(f"{env_id} config policy_frequency={_fmt(pol)} is above "
                       f"simulation_frequency={_fmt(sim)}: each step would simulate no frame "
                       "(nothing moves, nothing crashes); keep policy_frequency at or below "
                       "simulation_frequency")


# what each env maps to [0, 1] when it normalizes its reward: (the sum paid at worst, the sum
# paid at best, only under normalize_reward); equal sums divide by zero (every reward nan), and
# the best below the worst pays a crash most
NORMALIZED: dict[str, tuple[tuple[str, ...], tuple[str, ...], bool]] = {
    "highway": (("collision_reward",), ("high_speed_reward", "right_lane_reward"), True),
    "exit": (("collision_reward",), ("goal_reward",), True),
    "intersection": (("collision_reward",), ("arrived_reward",), True),
    "u-turn": (("collision_reward",), ("high_speed_reward", "left_lane_reward"), True),
    "roundabout": (("collision_reward",), ("high_speed_reward",), True),
    "merge": (("collision_reward", "merging_speed_reward"),
              ("high_speed_reward", "right_lane_reward"), False),
}


def _check_normalized(env_id: str, merged: dict[str, Any]) -> None:
    rule = next((r for prefix, r in NORMALIZED.items() if env_id.startswith(prefix)), None)
    if rule is None:
        return
    worst, best, flagged = rule
    if flagged and not merged.get("normalize_reward"):
        return
    terms = [merged.get(k) for k in (*worst, *best)]
    if not all(_finite(t) for t in terms):
        return
    low, high = sum(terms[:len(worst)]), sum(terms[len(worst):])
    if low < high:
        return
    flag = ", or set normalize_reward: false" if flagged else ""
    raise EnvError(f"{env_id} config: the reward is normalized between {' + '.join(worst)} "
                   f"({_fmt(low)}, what a crash pays) and {' + '.join(best)} ({_fmt(high)}, "
                   f"the best step), and {_fmt(low)} is not below {_fmt(high)}: every reward "
                   f"would be {'nan' if low == high else 'upside down'}; keep the first below "
                   f"the second{flag}")


def _check_relations(env_id: str, config: dict[str, Any], defaults: dict[str, Any]) -> None:
    check_frequencies(env_id, config)
    merged = {**defaults, **config}
    lane, lanes = merged.get("initial_lane_id"), merged.get("lanes_count")
    if _is_number(lane) and _is_number(lanes) and lane >= lanes:
        raise EnvError(f"{env_id} config initial_lane_id={_fmt(lane)} is past the last lane: "
                       f"lanes_count={_fmt(lanes)} gives lane ids 0 to {_fmt(lanes - 1)}; lower "
                       "initial_lane_id, raise lanes_count, or set it null (a random lane)")
    _check_normalized(env_id, merged)


def check_settings(env_id: str, config: Any = None, sim: str = DEFAULT_SIM) -> dict[str, Any]:
    """``config`` as a new dict, once every key, value and relation is one ``env_id`` can be
    made with on ``sim``; else an ``EnvError`` (a ``fastsim.SimError`` for what only EnvPool's
    port refuses) naming the key and what it may be."""
    check_sim(sim)
    check_env_id(env_id)
    if config is None:
        config = {}
    if not isinstance(config, Mapping):
        raise EnvError(f"{env_id} config: expected a mapping of highway-env settings "
                       f"(key: value), got {_short(config)}")
    config = dict(config)
    defaults = default_config(env_id)
    for key, value in config.items():
        _check_key(env_id, defaults, key, value)
    _check_relations(env_id, config, defaults)
    if sim == "envpool":
        envpool_settings(env_id, config)
    return config


def refused(env_id: str, config: dict[str, Any], error: BaseException,
            make: Callable[[dict[str, Any]], Any], who: str = "highway-env") -> EnvError:
    """The one line for ``error``, raised by ``who`` making ``env_id`` with ``config`` (already
    through ``check_settings``): the key that fails on its own (``make`` of that key alone,
    which closes what it makes), else all of them."""
    culprit = None
    if len(config) == 1:
        culprit = next(iter(config))
    else:
        for key in config:
            try:
                make({key: config[key]})
            except Exception:  # noqa: BLE001 - any failure of the key alone is its own
                culprit = key
                break
    why = str(error).strip().splitlines()[0][:200] if str(error).strip() else ""
    cause = f"{type(error).__name__}" + (f": {why}" if why else "")
    if culprit is not None:
        return EnvError(f"{env_id} config {culprit}={_short(config[culprit])}: {who} cannot "
                        f"make the env with it ({cause}); change {culprit} or leave it out")
    keys = ", ".join(map(str, config))
    return EnvError(f"{env_id} config: {who} cannot make the env with {keys} together "
                    f"({cause}); change one of them or leave it out")
