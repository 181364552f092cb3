"""The LLM off the critical path: every step is answered at once, by the cache, the LLM or the student.

A cache hit is free and always taken, and kept as a label (the student fits again only once a
few labels were news to it: fresh answers, or hits it would have answered otherwise). Otherwise
the reward student answers, and the LLM is asked in a worker thread when the student is unsure,
or for a random audit slice, as long as the calls stay within the budget (a share of the steps
so far). An answer that arrives after its step becomes a label for the student and a deferred
correction of that step's reward. The student's guess for an audited state is recorded before
it learns the label (during the cold start too, when the stand-in is paid instead), so the
audit agreement is an honest measure of its fidelity. Audits have their share of the budget;
the calls for unsure states have the rest.
"""

from __future__ import annotations

import hashlib
import random
import time
from collections import Counter
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

import numpy as np

from offline_llmrl.backends import backend_from_name
from offline_llmrl.cache import CachedBackend
from offline_llmrl.decision import Decision, DecisionRequest
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.rewards import RewardError
from offline_llmrl.rewards.episode import SOURCES
from offline_llmrl.rewards.settings import COLD, DEFAULT_BUDGET, check_audit_share
from offline_llmrl.rewards.student import (
    RewardStudent,
    available_mask,
    feature_spec,
    n_features,
    scene_features,
)


def prompt_digest(template: PromptTemplate, mode: str) -> str:
    """The hash of every fixed text of the prompt: its fixed prefix and the last-action line's
    template (``last_action.txt``), which the model reads before each scene."""
    text = template.fixed_prefix(mode) + "\n\0last_action\n" + template.parts["last_action"]
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def student_identity(backend: Any, template: PromptTemplate, mode: str) -> str:
    """What a student learned: the backend's model (by content, ``model_id``), the prompt's
    name, scene format and style (the style sets the scene's safety marks and the student's
    headway features) and the exact fixed text it read, and the answer mode."""
    return (f"{backend.name}:{backend.model_id}:{template.name}:{template.scene_format}:"
            f"{template.style}:{prompt_digest(template, mode)}:{mode}")


@dataclass
class Label:
    decision: Decision | None  # None: no LLM term (a cold start with ``cold="none"``)
    source: str  # llm | cache | student | cold
    ticket: int | None = None  # the LLM call made for this state, answered later


@dataclass
class _Pending:
    future: Future
    x: np.ndarray
    mask: np.ndarray
    guess: str | None  # the student's answer before the label, for an audited state
    audit: bool = False
    warm: bool = False  # asked once the student had its labels (not in the cold start)


class AmortizedLabeller:
    """Answers each request at once and keeps the LLM calls within ``budget`` of the steps."""

    def __init__(self, backend: Any, student: RewardStudent, template: PromptTemplate,
                 budget: float = DEFAULT_BUDGET, audit: float = 0.01, seed: int = 0,
                 confidence: float = 0.9, min_labels: int = 32, max_pending: int = 2,
                 fit_every: int = 4, fit_steps: int = 50, cold: str = "rules",
                 stand_in: Any = None, origin: str = "fresh") -> None:
        if cold not in COLD:
            raise RewardError(f"unknown cold-start answer {cold!r}; choose one of {', '.join(COLD)}")
        check_audit_share(budget, audit)
        if cold == "rules" and stand_in is None:
            stand_in = backend_from_name("lookahead" if template.scene_format == "lookahead"
                                    else "rules", style=template.style)
        self.cold, self.stand_in = cold, stand_in
        self.origin = origin  # what the student started from: fresh | shipped <file> | a run's
        self.backend = backend
        self.student = student
        self.headways, self.horizon = feature_spec(template)
        if student.n_features != n_features(template):
            raise RewardError(f"the reward student reads {student.n_features} features, the "
                              f"{template.scene_format} scene of prompt {template.name!r} gives "
                              f"{n_features(template)}; use a student made for this prompt")
        self.budget, self.audit = float(budget), float(audit)
        self.confidence, self.min_labels = confidence, min_labels
        self.max_pending, self.fit_every, self.fit_steps = max_pending, fit_every, fit_steps
        self._rng = random.Random(seed)
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="llm-labels")
        self._pending: dict[int, _Pending] = {}
        self._arrived: dict[int, Decision] = {}  # answered, not yet taken by the env that asked
        self._tickets = 0
        self._closed = False
        self._unfit = 0
        self.steps = self.calls = self.audits = self.audit_agree = self.failed = 0
        self.warm_audits = self.warm_audit_agree = 0  # the audits after the cold start
        self.audit_calls = 0  # calls made for audits (their own share of the budget)
        self.answered_in_time = 0
        self.sources: Counter[str] = Counter()
        self.warmup = {"labels": 0, "calls": 0, "wall_s": 0.0}

    def _features(self, request: DecisionRequest) -> tuple[np.ndarray, np.ndarray]:
        return (scene_features(request.scene, request.last_action, self.headways, self.horizon),
                available_mask(request.scene))

    def _lookup(self, request: DecisionRequest) -> Decision | None:
        return self.backend.lookup(request) if isinstance(self.backend, CachedBackend) else None

    def within_budget(self, share: float | None = None, calls: int | None = None) -> bool:
        """One more call keeps ``calls`` (all calls so far) at or under ``share`` (the budget)
        of the steps so far."""
        made = self.calls if calls is None else calls
        return made + 1 <= (self.budget if share is None else share) * self.steps

    def may_ask(self, audit: bool) -> bool:
        """An audit may call while all calls stay within the budget; an unsure state while
        the calls made for unsure states stay within what the audits leave of it (budget -
        audit share). Audit calls are counted once, against the whole budget."""
        if audit:
            return self.within_budget()
        return (self.within_budget(self.budget - self.audit, self.calls - self.audit_calls)
                and self.within_budget())

    def label(self, request: DecisionRequest) -> Label:
        self.steps += 1
        x, mask = self._features(request)
        hit = self._lookup(request)
        if hit is not None:
            # a cache hit is an answer the model gave before: a label always, a reason to fit
            # only when the student would have answered otherwise (most hits it already knows)
            known = (self.student.labels >= self.min_labels and hit.valid
                     and self.student.predict(x, mask).best == hit.best)
            self._learn(x, mask, hit, news=not known)
            self.sources["cache"] += 1
            return Label(hit, "cache")
        cold = self.student.labels < self.min_labels
        guess = None if cold else self.student.predict(x, mask)
        if guess is None:  # an untrained student's guess is never paid
            d = self.stand_in.decide(request) if self.cold == "rules" else None
            source = "cold"
        else:
            d = Decision(best=guess.best, second=guess.second if request.mode == "two" else None,
                         raw="", scores=None, extra={"source": "student",
                                                     "confidence": round(guess.confidence, 4)})
            source = "student"
        audit = self._rng.random() < self.audit
        unsure = guess is None or guess.disagreement > 0 or guess.confidence < self.confidence
        # audits have their share of the budget and skip the queue limit, so they always run
        ask = (self.may_ask(True) if audit else
               unsure and len(self._pending) < self.max_pending and self.may_ask(False))
        ticket = None
        if ask:
            self._tickets += 1
            ticket = self._tickets
            self.calls += 1
            self.audit_calls += audit
            # an audit scores the student's answer for the state against the LLM's, before
            # the student learns it: during the cold start the answer it would give, not the
            # stand-in's that is paid
            scored = None
            if audit:
                scored = (guess or self.student.predict(x, mask)).best
            self._pending[ticket] = _Pending(self._pool.submit(self.backend.decide, request), x,
                                             mask, scored, audit, warm=not cold)
        self.sources[source] += 1
        return Label(d, source, ticket)

    def collect(self, block: bool = False, tickets: set[int] | None = None) -> dict[int, Decision]:
        """The answers that arrived (all of them with ``block``); each one teaches the student
        once. ``tickets``: only these are handed out (the asking env's own, when several envs
        share the labeller); the others wait for the env that asked."""
        if block:
            waiting = [p.future for t, p in self._pending.items() if tickets is None or t in tickets]
            if waiting:
                wait(waiting)
        done = {t: p for t, p in self._pending.items() if p.future.done()}
        for t, p in done.items():
            del self._pending[t]
            d = p.future.result()
            self._arrived[t] = d
            if not d.valid:
                self.failed += 1
                continue
            if p.audit:
                self.audits += 1
                self.audit_agree += p.guess == d.best
                self.warm_audits += p.warm
                self.warm_audit_agree += p.warm and p.guess == d.best
            self._learn(p.x, p.mask, d)
        mine = [t for t in self._arrived if tickets is None or t in tickets]
        return {t: self._arrived.pop(t) for t in mine}

    def in_time(self, source: str = "student") -> None:
        """The LLM's answer reached its own step: that step's reward came from the LLM."""
        self.sources[source] -= 1
        self.sources["llm"] += 1
        self.answered_in_time += 1

    def _learn(self, x: np.ndarray, mask: np.ndarray, d: Decision, news: bool = True) -> None:
        """Keep ``d`` as a label; after ``fit_every`` labels that are news (a fresh answer, or
        a cache hit the student got wrong), fit."""
        if not d.valid:
            return
        self.student.add(x, mask, d.best, d.second)
        self._unfit += news
        if self._unfit >= self.fit_every:
            self.student.fit(self.fit_steps)
            self._unfit = 0

    def warm_up(self, requests: list[DecisionRequest]) -> None:
        """Label these states before training starts (cache hits cost nothing), then fit."""
        t0 = time.perf_counter()
        for r in requests:
            x, mask = self._features(r)
            self.warmup["calls"] += self._lookup(r) is None
            d = self.backend.decide(r)
            if d.valid:
                self.student.add(x, mask, d.best, d.second)
                self.warmup["labels"] += 1
        if requests:
            self.student.fit(steps=200)
        self.warmup["wall_s"] = round(time.perf_counter() - t0, 2)

    def counters(self) -> dict[str, Any]:
        """What a resumed run continues from: the budget's step count and every counter the
        summary reports (the student itself is saved beside them)."""
        return {"steps": self.steps, "calls": self.calls, "audits": self.audits,
                "audit_agree": self.audit_agree, "failed": self.failed,
                "warm_audits": self.warm_audits, "warm_audit_agree": self.warm_audit_agree,
                "audit_calls": self.audit_calls,
                "answered_in_time": self.answered_in_time, "tickets": self._tickets,
                "sources": dict(self.sources), "warmup": dict(self.warmup)}

    def restore(self, counters: dict[str, Any]) -> None:
        for k in ("steps", "calls", "audits", "audit_agree", "failed", "answered_in_time",
                  "warm_audits", "warm_audit_agree"):
            setattr(self, k, int(counters.get(k, 0)))
        self._tickets = int(counters.get("tickets", 0))
        # counters saved before audit calls were counted: the audits that arrived, at most
        self.audit_calls = int(counters.get("audit_calls", min(self.calls, self.audits)))
        self.sources = Counter(counters.get("sources", {}))
        self.warmup.update(counters.get("warmup", {}))

    @property
    def audit_agreement(self) -> float | None:
        return self.audit_agree / self.audits if self.audits else None

    def summary(self) -> dict[str, Any]:
        return {"budget": self.budget, "steps": self.steps, "llm_calls": self.calls,
                "llm_in_time": self.answered_in_time, "cold": self.cold,
                "started_from": self.origin,
                "llm_share": round(self.calls / self.steps, 4) if self.steps else None,
                "audits": self.audits, "audit_agreement": self.audit_agreement,
                # the same after the cold start, where an untrained student's answer is scored
                "warm_audits": self.warm_audits,
                "warm_audit_agreement": (self.warm_audit_agree / self.warm_audits
                                         if self.warm_audits else None),
                "failed_calls": self.failed, "student_labels": self.student.labels,
                **{f"from_{s}": self.sources[s] for s in SOURCES},
                **{f"warmup_{k}": v for k, v in self.warmup.items()}}

    def close(self) -> None:
        if self._closed:  # the envs of a vectorized run share one labeller
            return
        self._closed = True
        self.collect(block=True)
        self._pool.shutdown(wait=True)
