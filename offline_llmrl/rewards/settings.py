"""The reward settings a run is checked against before it starts: the LLM budget's (which
``amortized`` spends) and the proxy reward's (which ``proxy`` pays). No torch, no simulator, so
the command line reads them in a moment."""

from __future__ import annotations

from offline_llmrl.rewards import RewardError
from offline_llmrl.rewards.objectives import ProxyError

DEFAULT_BUDGET = 0.05  # share of steps that may call a model backend once its student is faithful
# what pays a step the model has not answered (``llm.stand_in``): ``none`` nothing, the step
# waits for the model (the default); a deterministic driver only where asked for by name:
# ``rules`` (the rules driver of the prompt's style), ``lookahead`` (the look-ahead driver), or
# ``twin`` (whichever of the two matches the prompt's scene: what run folders written with
# ``cold: rules`` were paid by)
STAND_INS = ("none", "rules", "lookahead", "twin")
# ``llm.pace``: ``faithful`` (the default) waits for the model's answer on every step until the
# reward student is shown faithful, and again whenever its audits fall; ``budget`` (the former
# way) never waits: the model is asked within the budget and the stand-in (or nothing) pays the
# steps an untrained student cannot
PACES = ("faithful", "budget")
FAITHFUL = 0.95  # the audit agreement a student must show before it pays in the model's place
TRUST_WINDOW = 50  # the recent scored answers the student is judged on
WARN_AGREEMENT = 0.9  # ``train`` warns when the warm audits agree less than this
WARN_STAND_IN = 0.05  # ... or when a stand-in paid more than this share of the steps
# model labels of a warm-up where no student is shipped for the model and prompt:
# scripts/warmup_curve.py measures the student's held-out agreement against the label count
DEFAULT_WARMUP = 400
# the names run folders written before the stand-in had its name used: ``cold: <name>``
LEGACY_COLD = {"rules": "twin", "none": "none"}


def check_stand_in(name: str) -> str:
    if name not in STAND_INS:
        raise RewardError(f"unknown --stand-in {name!r}; choose one of {', '.join(STAND_INS)}")
    return name


def check_pace(name: str) -> str:
    if name not in PACES:
        raise RewardError(f"unknown --llm-pace {name!r}; choose one of {', '.join(PACES)}")
    return name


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
