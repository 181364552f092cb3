"""Reward strategies: how a decision (and the env) become the agent's reward."""

from __future__ import annotations

import math
from dataclasses import dataclass

from offline_llmrl.decision import Decision

REWARDS = ("env", "absolute", "next-best", "combined", "proxy")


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
    """``sigmoid(a*(v-vmin)/(vmax-vmin) - b*collision + c*llm_reward)``; equal weights."""

    a: float = 1.0
    b: float = 1.0
    c: float = 1.0
    v_min: float = 20.0
    v_max: float = 30.0


def combined(speed: float, collision: bool, llm_reward: float,
             w: CombinedWeights = CombinedWeights()) -> float:
    span = max(w.v_max - w.v_min, 1e-9)
    v = min(max((speed - w.v_min) / span, 0.0), 1.0)
    return sigmoid(w.a * v - w.b * float(collision) + w.c * llm_reward)


def needs_two_answers(reward: str) -> bool:
    return reward == "next-best"


def needs_llm(reward: str) -> bool:
    return reward in ("absolute", "next-best", "combined")
