"""The reward settings a run is checked against before it starts: the LLM budget's (which
``amortized`` spends) and the proxy reward's (which ``proxy`` pays). No torch, no simulator, so
the command line reads them in a moment."""

from __future__ import annotations

from offline_llmrl.rewards import RewardError
from offline_llmrl.rewards.objectives import ProxyError

DEFAULT_BUDGET = 0.05  # share of steps that may call a model backend
# what a step is paid while the student has fewer than ``min_labels`` labels: ``rules`` the
# prompt's deterministic twin (the rules driver of its style, or the look-ahead driver for a
# look-ahead scene), ``none`` no LLM term (the env reward); never the untrained student's guess
COLD = ("rules", "none")


def check_audit_share(budget: float, audit: float) -> None:
    """The audits take their share of the budget first: an audit share at or above the budget
    leaves unsure states no call at all (every step audited under a budget of every step asks
    them all, and is allowed)."""
    if audit > 0 and audit >= budget and not budget >= 1.0:
        raise RewardError(f"the audit share {audit} is at or above the LLM budget {budget}: "
                          "no call would be left for the states the student is unsure of; "
                          "lower the audit share or raise --llm-budget")


CREDITS = ("last", "spread")
DEFAULT_CREDIT = "last"  # with gamma 0.97 for proxy runs (configs/<algo>.yml ``proxy:``)


def check_credit(credit: str) -> str:
    if credit not in CREDITS:
        raise ProxyError(f"unknown proxy credit {credit!r}; choose one of {', '.join(CREDITS)}")
    return credit


def proxy_weights(weights: dict[str, float] | None) -> tuple[float, float]:
    """(w_env, w_proxy) from ``{"env": ..., "proxy": ...}``; proxy reward only by default."""
    w = dict(weights or {})
    unknown = sorted(set(w) - {"env", "proxy"})
    if unknown:
        raise ProxyError(f"unknown proxy weight {unknown[0]!r}; use env and proxy")
    return float(w.get("env", 0.0)), float(w.get("proxy", 1.0))
