"""The episode judges: a Yes/No on "did the agent drive the way the user asked?".

``RulesJudge`` reads the recorded facts against the objective's ``rule.yml``; ``LLMJudge`` asks
any backend that completes a chat under a grammar (llama, openai, transformers), so it inherits
that backend's retries, error policy and decision cache. ``parse_yes_no`` is the paper's parser g.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from offline_llmrl.backends import (
    LLM_BACKENDS,
    Backend,
    BackendError,
    CompletionError,
    backend_class,
    backend_from_name,
)
from offline_llmrl.cache import CachedBackend, DecisionCache, unwrap
from offline_llmrl.models import default_judge_adapter_path, default_model_path
from offline_llmrl.paths import cache_path
from offline_llmrl.rewards.episode import Episode
from offline_llmrl.rewards.episode_text import MPS_TO_MPH, clock
from offline_llmrl.rewards.objectives import Objective, ProxyError, RuleThresholds, read_yes_no_grammar

JUDGES = ("rules", *LLM_BACKENDS)  # the rules judge, or an LLM judge over a model backend
MAX_TOKENS = 64  # a grammar stops at Yes/No; a server without one may say a sentence


_THINK = re.compile(r"<think>.*?</think>", re.S | re.I)
# a leading "No" followed by a lower-case word ("No collisions ...") is a determiner, not an answer
_LEAD = re.compile(r"^[\s*\"'`>#_\-(\[]*(?:(?:final\s+)?(?:answer|verdict)\s*[:\-]?\s*)?"
                   r"[*\"'`_(\[]*(yes|no(?!\s+(?-i:[a-z])))\b", re.I)
_ANSWER_IS = re.compile(r"(?:answer|verdict)\s*(?:is)?\s*[:\-]?\s*[*\"'`_]*(yes|no)\b", re.I)
# a bare yes/no that ends a clause; "no collisions" uses "no" as a determiner, not an answer
_BARE = re.compile(r"\b(yes|no)\b(?=\s*(?:[.!,;:)\]*\"'`]|$))", re.I)
_NEGATED = re.compile(r"\b(?:did\s*not|didn't|does\s*not|doesn't|failed\s+to)\s+(?:adhere|follow)\b",
                      re.I)
_AFFIRMED = re.compile(r"\b(?:adhered|did\s+adhere|does\s+adhere)\b", re.I)


def parse_yes_no(text: str) -> int | None:
    """Parser g: 1 for Yes, 0 for No, None when the answer says neither (or both)."""
    text = _THINK.sub("", text or "").strip()
    lead = _LEAD.match(text)
    if lead:
        return int(lead.group(1).lower() == "yes")
    said = _ANSWER_IS.findall(text)
    if said:
        return int(said[-1].lower() == "yes")
    words = {w.lower() for w in _BARE.findall(text)}
    if len(words) == 1:
        return int(words == {"yes"})
    if words:
        return None
    neg, aff = bool(_NEGATED.search(text)), bool(_AFFIRMED.search(text))
    if neg != aff:
        return int(aff)
    return None


@dataclass(frozen=True)
class Verdict:
    yes: bool
    raw: str = ""  # the judge's answer as given (the rules judge: its reasons)
    valid: bool = True  # False: the answer was unreadable or the call failed
    latency_s: float = 0.0
    judge: str = ""
    reasons: tuple[str, ...] = ()  # the rules judge: every rule the episode broke

    @property
    def reward(self) -> float:
        return 1.0 if self.yes else 0.0

    @property
    def answer(self) -> str:
        return "Yes" if self.yes else "No"


class Judge(Protocol):
    name: str

    def judge(self, episode: Episode, messages: list[dict[str, str]]) -> Verdict: ...


class RulesJudge:
    """Judges from the recorded facts with the thresholds of ``rule.yml``; no model."""

    def __init__(self, rule: RuleThresholds, objective: str = "") -> None:
        self.rule = rule
        self.name = f"rules-{objective}" if objective else "rules"

    def broken(self, ep: Episode) -> list[tuple[str, str]]:
        """Every rule the episode broke: its name (collision, headway, lane_changes, speed)
        and the words for it; empty means Yes."""
        r, out = self.rule, []
        if ep.collision and not r.allow_collision:
            out.append(("collision", f"collision at {clock(ep.collision_time_s or 0.0)}"))
        run = ep.longest_close_run(r.min_headway_s)
        if run > r.max_close_steps:
            out.append(("headway", f"headway under {r.min_headway_s:g} s for {run} steps in a row "
                                   f"(at most {r.max_close_steps})"))
        minutes = ep.duration_s / 60.0
        rate = ep.lane_changes / minutes if minutes > 0 else 0.0
        if rate > r.max_lane_changes_per_min:
            out.append(("lane_changes", f"{ep.lane_changes} lane changes in {ep.duration_s:.0f} s "
                                        f"= {rate:.1f}/min (at most "
                                        f"{r.max_lane_changes_per_min:g}/min)"))
        mph = ep.mean_speed * MPS_TO_MPH
        if mph < r.min_mean_speed_mph:
            out.append(("speed", f"mean speed {mph:.1f} mph (at least {r.min_mean_speed_mph:g})"))
        return out

    def reasons(self, ep: Episode) -> list[str]:
        """Every rule the episode broke, in words; empty means Yes."""
        return [words for _, words in self.broken(ep)]

    def judge(self, episode: Episode, messages: list[dict[str, str]] | None = None) -> Verdict:
        t0 = time.perf_counter()
        broken = self.reasons(episode)
        raw = "Yes" if not broken else "No: " + "; ".join(broken)
        return Verdict(yes=not broken, raw=raw, latency_s=time.perf_counter() - t0, judge=self.name,
                       reasons=tuple(broken))


class LLMJudge:
    """A backend's answer to the objective's question, constrained to Yes | No where it can be.

    A call that gives no text follows the backend's ``on_error`` (``fallback``: the rules
    judge's verdict; ``zero``: No; ``fail``: raise); backends without one fail.
    """

    name = "llm"

    def __init__(self, backend: Backend, fallback: RulesJudge | None = None,
                 objective: Objective | None = None) -> None:
        self.backend = backend
        self.objective = objective  # the prompt this judge must read (None: the caller's)
        self.on_error = getattr(unwrap(backend), "on_error", "fail")
        self.fallback = fallback
        self.model_id = backend.model_id
        self.label = f"{backend.name}-{backend.model_id}"
        self._grammar = read_yes_no_grammar()

    def judge(self, episode: Episode, messages: list[dict[str, str]]) -> Verdict:
        t0 = time.perf_counter()
        try:
            text = self.backend.complete(messages, self._grammar, MAX_TOKENS).strip()
        except CompletionError as e:
            if self.on_error == "fail":
                raise
            why = str(e).splitlines()[0]
            if self.on_error == "fallback" and self.fallback is not None:
                v = self.fallback.judge(episode, messages)
                return Verdict(yes=v.yes, raw=f"{why}; {v.raw}", valid=False,
                               latency_s=time.perf_counter() - t0, judge=v.judge)
            return Verdict(yes=False, raw=why, valid=False, latency_s=time.perf_counter() - t0,
                           judge=self.label)
        g = parse_yes_no(text)
        return Verdict(yes=g == 1, raw=text, valid=g is not None,
                       latency_s=time.perf_counter() - t0, judge=self.label)

    def close(self) -> None:
        closer = getattr(unwrap(self.backend), "close", None)
        if closer is not None:
            closer()


def make_judge(kind: str, objective: Objective, options: dict[str, Any] | None = None,
               cache: bool = True) -> Judge:
    """The rules judge, or an ``LLMJudge`` over the backend ``kind`` built with ``options``."""
    rules = RulesJudge(objective.rule, objective.name) if objective.rule is not None else None
    if kind == "rules":
        if rules is None:
            raise ProxyError(f"objective {objective.name!r} has no rule.yml; the rules judge "
                             "needs one (see prompts/proxy/conservative/rule.yml)")
        return rules
    if kind not in JUDGES:
        raise BackendError(f"--reward proxy judges with {', '.join(JUDGES)}; got backend {kind!r}")
    opts = dict(options or {})
    reads = None
    if "adapter" in backend_class(kind).options and opts.get("adapter") is None:
        # the bundled model judges with the adapter taught to judge, on the prompt it learned
        # (prompts/proxy/adapter-<objective>); any other model reads the objective as given
        bundled = opts.get("model") is None or \
            Path(opts["model"]).resolve() == default_model_path().resolve()
        taught = default_judge_adapter_path() if bundled else None
        opts["adapter"] = str(taught) if taught is not None else "none"
        if taught is not None:
            reads = objective.adapter()
    backend = backend_from_name(kind, **opts)
    if cache:
        backend = CachedBackend(backend, DecisionCache(cache_path()))
    return LLMJudge(backend, fallback=rules, objective=reads)
