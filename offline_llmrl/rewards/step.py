"""Per-step rewards: how a decision (and the env) become the agent's reward for one step."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

from offline_llmrl.decision import Decision
from offline_llmrl.rewards import RewardError


def absolute(action: str, d: Decision) -> float:
    """1 if the agent took the LLM's answer, else 0."""
    return 1.0 if action == d.best else 0.0


def next_best(action: str, d: Decision) -> float:
    """1 for the best answer, 0.5 for the second best, else 0."""
    if action == d.best:
        return 1.0
    if d.second is not None and action == d.second:
        return 0.5
    return 0.0


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


@dataclass(frozen=True)
class CombinedWeights:
    """``sigmoid(a*(v-vmin)/(vmax-vmin) - b*collision + c*llm_reward)``.

    The class's own values are the paper's equal weights; a training run takes its defaults from
    the shipped ``configs/rewards.yml`` (``default_weights``) instead.
    """

    a: float = 1.0
    b: float = 1.0
    c: float = 1.0
    v_min: float = 20.0
    v_max: float = 30.0


# the weights configs/rewards.yml sets, per reward that has any (the speed range is the env's)
WEIGHTED: dict[str, tuple[str, ...]] = {"combined": ("a", "b", "c"), "env-llm": ("c",)}


@functools.cache
def _shipped_weights(reward: str) -> tuple[tuple[str, float], ...]:
    import yaml

    from offline_llmrl.paths import data_dir

    keys = WEIGHTED[reward]
    table = yaml.safe_load((data_dir("configs") / "rewards.yml").read_text()) or {}
    own = table.get(reward) or {}
    unknown = sorted(set(own) - set(keys))
    if unknown:
        raise RewardError(f"configs/rewards.yml: unknown {reward} weight {unknown[0]!r}; "
                          f"use {', '.join(keys)}")
    return tuple((k, float(own.get(k, getattr(CombinedWeights, k)))) for k in keys)


def default_weights(weights: dict[str, float] | None = None,
                    reward: str = "combined") -> dict[str, float]:
    """``reward``'s weights from ``configs/rewards.yml`` (the combined reward's a, b and c; the
    env-llm reward's c), with ``weights`` (a run's own, any of a, b, c, v_min, v_max) over them."""
    return {**dict(_shipped_weights(reward)), **(weights or {})}


def combined(speed: float, collision: bool, llm_reward: float,
             w: CombinedWeights = CombinedWeights()) -> float:
    span = max(w.v_max - w.v_min, 1e-9)
    v = min(max((speed - w.v_min) / span, 0.0), 1.0)
    return sigmoid(w.a * v - w.b * float(collision) + w.c * llm_reward)


def env_llm(env_reward: float, llm_reward: float, w: CombinedWeights = CombinedWeights()) -> float:
    """The env's own reward, less ``c`` for each step the agent overrides the LLM's answer.

    Never more than the env reward: a positive per-step term (every step of ``combined`` is
    paid sigmoid(...) > 0) pays an episode for each step it lasts, so an agent learns to put
    off what ends it; where the env's goal ends the episode (intersection-v0's arrival) that
    is the goal itself. Here a step's LLM term only costs, and the env's own terms (its arrival
    bonus, its crash penalty) keep their weight.
    """
    return env_reward - w.c * (1.0 - llm_reward)


# the LLM term of each per-step reward; ``combined`` mixes its term with speed and collision,
# ``env-llm`` with the env's own reward
LLM_TERMS: dict[str, Callable[[str, Decision], float]] = {
    "absolute": absolute, "next-best": next_best, "combined": absolute, "env-llm": absolute}


def step_reward(reward: str, action: str, d: Decision | None, env_reward: float, speed: float,
                crashed: bool, weights: CombinedWeights = CombinedWeights()
                ) -> tuple[float, float | None]:
    """``(shaped, llm_reward)`` of one step; the env reward where there is no decision."""
    term = LLM_TERMS.get(reward)
    if term is None or d is None:
        return env_reward, None
    llm = term(action, d)
    if reward == "combined":
        return combined(speed, crashed, llm, weights), llm
    if reward == "env-llm":
        return env_llm(env_reward, llm, weights), llm
    return llm, llm
