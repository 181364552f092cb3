"""Rewards: what the agent is paid, per step from a decision or per episode from a verdict.

``REWARDS`` is the one table of reward names; each entry says whether the reward needs an LLM,
how many answers it asks for and whether it pays per step or per episode. The modules:

- ``step``: the per-step formulas (absolute, next-best, combined, env-llm) and their weights
- ``shaping``: the training env's wrapper for per-step rewards (scene -> prompt -> backend)
- ``episode``: the per-episode record (``StepFact``, ``Episode``) and the training statistics
- ``episode_text``: the episode as text for a judge (rho3)
- ``objectives``: the user's objective (rho1, rho2, rho4) and its rule thresholds
- ``judges``: the Yes/No judges: the rules judge and one LLM judge over any backend
- ``proxy``: the training env's wrapper for the per-episode verdict
"""

from __future__ import annotations

from dataclasses import dataclass

from offline_llmrl.errors import OfflineLLMRLError


class RewardError(OfflineLLMRLError):
    """A reward name or setting that cannot be used; one line naming the fix."""


@dataclass(frozen=True)
class RewardSpec:
    name: str
    per: str  # "step": paid every step; "episode": a verdict on the whole episode
    answers: int  # LLM answers per step: 0 none, 1 the best, 2 the best and the second
    help: str

    @property
    def needs_llm(self) -> bool:
        return self.answers > 0 or self.per == "episode"

    @property
    def mode(self) -> str:
        """The decision request's answer shape: ``one`` or ``two``."""
        return "two" if self.answers == 2 else "one"


REWARDS: dict[str, RewardSpec] = {s.name: s for s in (
    RewardSpec("env", "step", 0, "highway-env's own reward (the baseline)"),
    RewardSpec("absolute", "step", 1, "1 if the agent took the LLM's answer, else 0"),
    RewardSpec("next-best", "step", 2, "1 / 0.5 / 0 for the best / second-best / other answer"),
    RewardSpec("combined", "step", 1, "sigmoid(a*speed - b*collision + c*absolute)"),
    RewardSpec("env-llm", "step", 1, "the env reward - c for each step off the LLM's answer"),
    RewardSpec("proxy", "episode", 0, "the judge's Yes/No on the whole episode"),
)}


def reward_spec(name: str) -> RewardSpec:
    try:
        return REWARDS[name]
    except KeyError:
        raise RewardError(f"unknown reward {name!r}; choose one of {', '.join(REWARDS)}") from None
