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


WEIGHT_KEYS = ("a", "b", "c")  # the weights configs/rewards.yml sets (the speed range is the env's)


@functools.lru_cache(maxsize=1)
def _shipped_weights() -> tuple[tuple[str, float], ...]:
    import yaml

    from offline_llmrl.paths import data_dir

    table = yaml.safe_load((data_dir("configs") / "rewards.yml").read_text()) or {}
    combined_table = table.get("combined") or {}
    unknown = sorted(set(combined_table) - set(WEIGHT_KEYS))
    if unknown:
        raise RewardError(f"configs/rewards.yml: unknown combined weight {unknown[0]!r}; "
                          f"use {', '.join(WEIGHT_KEYS)}")
    return tuple((k, float(combined_table.get(k, getattr(CombinedWeights, k))))
                 for k in WEIGHT_KEYS)


def default_weights(weights: dict[str, float] | None = None) -> dict[str, float]:
    """The combined reward's a, b and c from ``configs/rewards.yml``, with ``weights`` (a run's
    own, any of a, b, c, v_min, v_max) over them."""
    return {**dict(_shipped_weights()), **(weights or {})}


def combined(speed: float, collision: bool, llm_reward: float,
             w: CombinedWeights = CombinedWeights()) -> float:
    span = max(w.v_max - w.v_min, 1e-9)
    v = min(max((speed - w.v_min) / span, 0.0), 1.0)
    return sigmoid(w.a * v - w.b * float(collision) + w.c * llm_reward)


# the LLM term of each per-step reward; ``combined`` mixes its term with speed and collision
LLM_TERMS: dict[str, Callable[[str, Decision], float]] = {
    "absolute": absolute, "next-best": next_best, "combined": absolute}


def step_reward(reward: str, action: str, d: Decision | None, env_reward: float, speed: float,
                crashed: bool, weights: CombinedWeights = CombinedWeights()
                ) -> tuple[float, float | None]:
    """``(shaped, llm_reward)`` of one step; the env reward where there is no decision."""
    term = LLM_TERMS.get(reward)
    if term is None or d is None:
        return env_reward, None
    llm = term(action, d)
    return (combined(speed, crashed, llm, weights) if reward == "combined" else llm), llm
