"""The reward is the model's: every step is paid by the model, the cache of its answers, or a
reward student of that model, and by a stand-in driver only where one is asked for by name.

A cache hit is free and always taken, and kept as a label (the student fits again only once a
few labels were news to it: fresh answers, or hits it would have answered otherwise). Until the
student is shown faithful (``FAITHFUL`` agreement with the model on the last ``TRUST_WINDOW``
answers it was scored on, or a shipped / warm-up student whose held-out agreement reached it),
every step asks the model and the step waits for the answer (``pace="faithful"``, the default):
how much the model shapes the agent does not depend on how fast the machine steps. Once it is
faithful the student answers, and the model is asked in a worker thread when the student is
unsure, or for a random audit slice, within the budget (a share of the steps so far); when the
audits show the student below ``FAITHFUL`` (the Wilson upper bound of its recent agreement under
it), the steps wait for the model again. ``pace="budget"`` is the former way: the model is only
asked within the budget and never waited for, and while the student is untrained the stand-in
(``stand_in``: none, rules, lookahead or the prompt's twin) pays, or nothing does.

An answer that arrives after its step becomes a label for the student and a deferred correction
of that step's reward. The student's guess for a scored state is recorded before it learns the
label, so the audit agreement is an honest measure of its fidelity. Audits have their share of
the budget; the calls for unsure states have the rest.
"""

from __future__ import annotations

import hashlib
import math
import random
import sys
import time
from collections import Counter, deque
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
from offline_llmrl.rewards.settings import (
    DEFAULT_BUDGET,
    FAITHFUL,
    TRUST_WINDOW,
    check_audit_share,
    check_pace,
    check_stand_in,
)
from offline_llmrl.rewards.student import (
    RewardStudent,
    available_mask,
    feature_spec,
    n_features,
    reads,
    scene_features,
)


def prompt_digest(template: PromptTemplate, mode: str) -> str:
    """The hash of every fixed text of the prompt: its fixed prefix and the last-action line's
    template (``last_action.txt``), which the model reads before each scene."""
    text = template.fixed_prefix(mode) + "\n\0last_action\n" + template.parts["last_action"]
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def student_identity(backend: Any, template: PromptTemplate, mode: str) -> str:
    """What a student learned: the backend's model (by content, ``model_id``), the prompt's
    name (``identity_name``: a renamed adapter prompt's name when the students were fitted,
    ``student-<style>``, under either name), scene format and style (the style sets the
    scene's safety marks and the student's headway features) and the exact fixed text it read,
    and the answer mode."""
    return (f"{backend.name}:{backend.model_id}:{template.identity_name}:{template.scene_format}:"
            f"{template.style}:{prompt_digest(template, mode)}:{mode}")


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float] | None:
    """The Wilson score interval of ``k`` successes in ``n`` (95 % by default)."""
    if n <= 0:
        return None
    p = k / n
    d = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, centre - half), min(1.0, centre + half)


def stand_in_backend(name: str, template: PromptTemplate) -> Any:
    """The deterministic driver a ``stand_in`` name asks for, in the prompt's style (``twin``:
    the look-ahead for a look-ahead scene, else the rules driver); None for ``none``."""
    if name == "none":
        return None
    if name == "twin":
        name = "lookahead" if template.scene_format == "lookahead" else "rules"
    return backend_from_name(name, style=template.style)


@dataclass
class Label:
    decision: Decision | None  # None: no LLM term (yet: a waited step's answer comes after)
    source: str  # llm | cache | student | stand_in | none
    ticket: int | None = None  # the LLM call made for this state, answered later
    wait: bool = False  # the step waits for this answer (a student not yet shown faithful)


@dataclass
class _Pending:
    future: Future
    x: np.ndarray
    mask: np.ndarray
    guess: str | None  # the student's answer before the label, for an audited state
    audit: bool = False
    warm: bool = False  # asked once the student had its labels (not in the cold start)
    scored: bool = False  # the student's guess counts towards its recent agreement


class AmortizedLabeller:
    """Answers each request at once and keeps the LLM calls within ``budget`` of the steps."""

    def __init__(self, backend: Any, student: RewardStudent, template: PromptTemplate,
                 budget: float = DEFAULT_BUDGET, audit: float = 0.01, seed: int = 0,
                 confidence: float = 0.9, min_labels: int = 32, max_pending: int = 2,
                 fit_every: int = 4, fit_steps: int = 50, stand_in: str = "none",
                 pace: str = "faithful", parallel: int = 1, faithful: bool = False,
                 origin: str = "fresh") -> None:
        check_stand_in(stand_in)
        check_pace(pace)
        check_audit_share(budget, audit)
        self.stand_in_name, self.pace = stand_in, pace
        self.stand_in = stand_in_backend(stand_in, template)
        self.origin = origin  # what the student started from: fresh | shipped <file> | a run's
        self.backend = backend
        self.student = student
        self.headways, self.horizon = feature_spec(template)
        if not reads(template, student.n_features):
            raise RewardError(f"the reward student reads {student.n_features} features, the "
                              f"{template.scene_format} scene of prompt {template.name!r} gives "
                              f"{n_features(template)}; use a student made for this prompt")
        self.budget, self.audit = float(budget), float(audit)
        self.confidence, self.min_labels = confidence, min_labels
        self.max_pending, self.fit_every, self.fit_steps = max_pending, fit_every, fit_steps
        self._rng = random.Random(seed)
        # a server answers several requests at once; an in-process model one at a time
        self.parallel = max(1, int(parallel)) if getattr(backend, "parallel", False) else 1
        self._pool = ThreadPoolExecutor(self.parallel, thread_name_prefix="llm-labels")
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
        self.warmup: dict[str, Any] = {"labels": 0, "calls": 0, "wall_s": 0.0}
        # shown faithful: the student pays in the model's place (until its audits fall)
        self.trusted = bool(faithful)
        self.recent: deque[bool] = deque(maxlen=TRUST_WINDOW)  # its latest scored guesses
        self.waited = 0  # steps that waited for the model's answer
        self.wait_s = 0.0
        self.trust_changes: list[tuple[int, bool]] = []  # (step, trusted from then on)

    def _features(self, request: DecisionRequest) -> tuple[np.ndarray, np.ndarray]:
        x = scene_features(request.scene, request.last_action, self.headways, self.horizon)
        return x[: self.student.n_features], available_mask(request.scene)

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

    @property
    def waits(self) -> bool:
        """Steps wait for the model: the faithful pace, with a student not yet shown faithful."""
        return self.pace == "faithful" and not self.trusted

    def label(self, request: DecisionRequest) -> Label:
        """The answer for one step's state, at once, or a ticket the step waits for."""
        self.steps += 1
        x, mask = self._features(request)
        hit = self._lookup(request)
        if hit is not None:
            # a cache hit is an answer the model gave before: a label always, a reason to fit
            # only when the student would have answered otherwise (most hits it already knows)
            known = (self.student.labels >= self.min_labels and hit.valid
                     and self.student.predict(x, mask).best == hit.best)
            self._learn(x, mask, hit, news=not known)
            return Label(hit, "cache")
        cold = self.student.labels < self.min_labels
        guess = None if cold else self.student.predict(x, mask)
        if self.waits:
            # the model pays this step: the step waits for its answer, which also scores the
            # student's guess (before it learns the label) towards being shown faithful
            ticket = self._submit(request, x, mask, guess.best if guess else None, audit=False,
                                  warm=not cold, scored=guess is not None)
            return Label(None, "none", ticket, wait=True)
        if guess is None:  # an untrained student's guess is never paid
            d = self.stand_in.decide(request) if self.stand_in is not None else None
            source = "stand_in" if d is not None else "none"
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
            # an audit scores the student's answer for the state against the LLM's, before
            # the student learns it: during the cold start the answer it would give, not the
            # stand-in's that is paid
            scored = (guess or self.student.predict(x, mask)).best if audit else None
            ticket = self._submit(request, x, mask, scored, audit=audit, warm=not cold,
                                  scored=audit and not cold)
            self.audit_calls += audit
        return Label(d, source, ticket)

    def _submit(self, request: DecisionRequest, x: np.ndarray, mask: np.ndarray,
                guess: str | None, audit: bool, warm: bool, scored: bool) -> int:
        self._tickets += 1
        self.calls += 1
        self._pending[self._tickets] = _Pending(self._pool.submit(self.backend.decide, request),
                                                x, mask, guess, audit, warm, scored)
        return self._tickets

    def pay(self, source: str) -> None:
        """One step was paid by ``source`` (counted when the step is taken)."""
        self.sources[source] += 1

    def wait_for(self, ticket: int) -> None:
        """Block until the answer for ``ticket`` is in (a step that waits for the model)."""
        p = self._pending.get(ticket)
        if p is not None and not p.future.done():
            t0 = time.perf_counter()
            wait([p.future])
            self.wait_s += time.perf_counter() - t0
        self.waited += 1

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
            if p.scored:
                self._score(p.guess == d.best)
            self._learn(p.x, p.mask, d)
        mine = [t for t in self._arrived if tickets is None or t in tickets]
        return {t: self._arrived.pop(t) for t in mine}

    def _score(self, agreed: bool) -> None:
        """One scored guess of the trained student: shown faithful once its last
        ``TRUST_WINDOW`` agree at ``FAITHFUL`` or more; no longer once the Wilson upper bound of
        its recent agreement is under ``FAITHFUL``."""
        self.recent.append(agreed)
        n, k = len(self.recent), sum(self.recent)
        if not self.trusted:
            if (n >= TRUST_WINDOW and k >= FAITHFUL * n
                    and self.student.labels >= self.min_labels):
                self.trusted = True
                self.trust_changes.append((self.steps, True))
        elif n >= 20 and wilson(k, n)[1] < FAITHFUL:
            self.trusted = False
            self.trust_changes.append((self.steps, False))

    def in_time(self, source: str = "student") -> None:
        """The LLM's answer reached its own step: that step's reward came from the LLM (the
        step is counted as the model's when it is paid, ``pay``)."""
        self.answered_in_time += 1

    def paid_late(self, source: str) -> None:
        """A late answer corrected a step that ``source`` had paid: it is the model's now."""
        self.sources[source] -= 1
        self.sources["llm"] += 1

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

    def warm_up(self, requests: list[DecisionRequest], progress: bool = True) -> None:
        """The model labels these states before training starts, ``parallel`` requests in
        flight (cache hits cost nothing, and every answer goes to the cache); the student is
        fitted on four fifths and scored on the rest (shown faithful at ``FAITHFUL`` or more),
        then fitted on them all."""
        t0 = time.perf_counter()
        feats = [self._features(r) for r in requests]
        calls = Counter()

        def ask(request: DecisionRequest) -> Decision:
            calls["model"] += self._lookup(request) is None  # a cache hit costs nothing
            return self.backend.decide(request)
        bar = None
        if progress and requests:
            from tqdm import tqdm

            bar = tqdm(total=len(requests), desc="warm-up labels", unit="label", file=sys.stderr)
        futures = [self._pool.submit(ask, r) for r in requests]
        answers = []
        for f in futures:
            answers.append(f.result())
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        self.warmup["calls"] += calls["model"]
        labelled = [(x, m, d) for (x, m), d in zip(feats, answers, strict=True) if d.valid]
        self.failed += len(answers) - len(labelled)
        held = labelled[4::5]  # every fifth state scores the student fitted on the others
        for i, (x, m, d) in enumerate(labelled):
            if i % 5 != 4:
                self.student.add(x, m, d.best, d.second)
        if labelled:
            self.student.fit(steps=200)
        agree = sum(self.student.predict(x, m).best == d.best for x, m, d in held)
        for x, m, d in held:
            self.student.add(x, m, d.best, d.second)
        if held:
            self.student.fit(steps=50)
        ci = wilson(agree, len(held))
        self.warmup.update({
            "labels": self.warmup["labels"] + len(labelled), "held_out": len(held),
            "held_out_agreement": round(agree / len(held), 4) if held else None,
            "held_out_ci95": [round(v, 4) for v in ci] if ci else None,
            "parallel": self.parallel})
        if held and agree >= FAITHFUL * len(held) and self.student.labels >= self.min_labels:
            self.trusted = True
        self.warmup["faithful"] = self.trusted
        self.warmup["wall_s"] = round(time.perf_counter() - t0, 2)

    def counters(self) -> dict[str, Any]:
        """What a resumed run continues from: the budget's step count and every counter the
        summary reports (the student itself is saved beside them)."""
        return {"steps": self.steps, "calls": self.calls, "audits": self.audits,
                "audit_agree": self.audit_agree, "failed": self.failed,
                "warm_audits": self.warm_audits, "warm_audit_agree": self.warm_audit_agree,
                "audit_calls": self.audit_calls,
                "answered_in_time": self.answered_in_time, "tickets": self._tickets,
                "sources": dict(self.sources), "warmup": dict(self.warmup),
                "trusted": self.trusted, "recent": [int(v) for v in self.recent],
                "waited": self.waited, "wait_s": round(self.wait_s, 3),
                "trust_changes": self.trust_changes}

    def restore(self, counters: dict[str, Any]) -> None:
        for k in ("steps", "calls", "audits", "audit_agree", "failed", "answered_in_time",
                  "warm_audits", "warm_audit_agree"):
            setattr(self, k, int(counters.get(k, 0)))
        self._tickets = int(counters.get("tickets", 0))
        # counters saved before audit calls were counted: the audits that arrived, at most
        self.audit_calls = int(counters.get("audit_calls", min(self.calls, self.audits)))
        sources = dict(counters.get("sources", {}))
        if "cold" in sources:  # counters written before the stand-in had its name
            sources["stand_in" if self.stand_in is not None else "none"] = sources.pop("cold")
        self.sources = Counter(sources)
        self.warmup.update(counters.get("warmup", {}))
        if "trusted" in counters:
            self.trusted = bool(counters["trusted"])
        self.recent.extend(bool(v) for v in counters.get("recent", ()))
        self.waited = int(counters.get("waited", 0))
        self.wait_s = float(counters.get("wait_s", 0.0))
        self.trust_changes = [tuple(c) for c in counters.get("trust_changes", ())]

    @property
    def audit_agreement(self) -> float | None:
        return self.audit_agree / self.audits if self.audits else None

    def summary(self) -> dict[str, Any]:
        warm_ci = wilson(self.warm_audit_agree, self.warm_audits)
        return {"budget": self.budget, "pace": self.pace, "stand_in": self.stand_in_name,
                "steps": self.steps, "llm_calls": self.calls,
                "llm_in_time": self.answered_in_time, "started_from": self.origin,
                "llm_share": round(self.calls / self.steps, 4) if self.steps else None,
                "audits": self.audits, "audit_agreement": self.audit_agreement,
                # the same once the student had its labels, with its 95 % Wilson interval
                "warm_audits": self.warm_audits,
                "warm_audit_agreement": (self.warm_audit_agree / self.warm_audits
                                         if self.warm_audits else None),
                "warm_audit_ci95": [round(v, 4) for v in warm_ci] if warm_ci else None,
                "faithful": self.trusted, "waited_steps": self.waited,
                "wait_s": round(self.wait_s, 2),
                "trust_changes": [list(c) for c in self.trust_changes],
                "failed_calls": self.failed, "student_labels": self.student.labels,
                **{f"from_{s}": self.sources[s] for s in SOURCES},
                **{f"warmup_{k}": v for k, v in self.warmup.items()}}

    def close(self) -> None:
        if self._closed:  # the envs of a vectorized run share one labeller
            return
        self._closed = True
        self.collect(block=True)
        self._pool.shutdown(wait=True)
