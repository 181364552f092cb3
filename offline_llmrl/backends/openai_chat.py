"""Any OpenAI-compatible chat server (OpenAI itself, llama.cpp's server, vLLM) as a backend.

Faults never stop a training run: timeouts, connection errors, 408/409/429 and 5xx are retried
with a bounded exponential backoff; after that ``on_error`` decides (``fallback``: the rules
backend's decision, ``zero``: no LLM reward, ``fail``: raise ``BackendError``). An answer that
names no action (or one the scene does not offer) is handled the same way. ``stats`` counts
what happened for the run summary.

Constrained answers: once per server the backend finds what it takes, in this order, and keeps
it (``constraint``, in the run summary as ``llm_constraint``): a JSON-schema response format
whose ``decision`` is an enum of the scene's available actions (OpenAI's ``json_schema``, as
vLLM and llama.cpp's own server take it), then ``json_object`` with a ``schema``
(llama-cpp-python's server), then llama.cpp's ``grammar`` field, then free text read by the
parser. A server that rejects a form (HTTP 400 or 422) is asked again with the next one.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import time
from typing import Any
from urllib.parse import urlparse

from offline_llmrl.backends.base import BackendError, CompletionError, check_on_error
from offline_llmrl.backends.rules import RulesBackend
from offline_llmrl.decision import (
    Decision,
    DecisionRequest,
    ParseError,
    narrow_grammar,
    parse_answer,
    read_grammar,
)

log = logging.getLogger(__name__)

NO_DECISION = "NONE"  # matches no action, so every reward strategy gives it 0
_RETRY_STATUS = (408, 409, 429)
_REJECTED = (400, 422)  # a request field the server does not take
CONSTRAINTS = ("json_schema", "json_object", "grammar", "none")  # tried in this order
CONSTRAIN = ("auto", *CONSTRAINTS)
DUMMY_KEY = "sk-no-key-needed"


class _Fault(Exception):
    """A call that gave no usable answer; ``raw`` is whatever text came back."""

    def __init__(self, reason: str, raw: str = "") -> None:
        super().__init__(reason)
        self.raw = raw


def is_loopback(url: str) -> bool:
    host = urlparse(url).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class OpenAIBackend:
    """Chat completions through the official ``openai`` client, greedy, with its own retries."""

    name = "openai"
    # no api_key: options are written to the run's config.yml
    options = ("model", "base_url", "timeout_s", "on_error", "max_retries", "backoff_s",
               "backoff_max_s", "max_tokens", "grammar", "constrain")
    overlaps = True  # decide() waits outside the GIL: worth a worker thread
    parallel = True  # a server answers several requests at once: one per env in flight

    def __init__(self, model: str = "gpt-3.5-turbo-1106", base_url: str | None = None,
                 timeout_s: float = 30.0, on_error: str = "fallback", max_retries: int = 3,
                 backoff_s: float = 0.5, backoff_max_s: float = 8.0, max_tokens: int = 256,
                 grammar: bool = True, style: str = "default", api_key: str | None = None,
                 constrain: str = "auto") -> None:
        check_on_error(on_error)
        if constrain not in CONSTRAIN:
            raise BackendError(f"unknown constrain {constrain!r}; choose one of {', '.join(CONSTRAIN)}")
        try:
            import openai
        except ImportError:
            raise BackendError("the openai backend needs the openai package: "
                               "pip install 'offline-llmrl[openai]'") from None
        base_url = base_url or os.environ.get("OPENAI_BASE_URL") or None
        key = api_key or os.environ.get("OPENAI_API_KEY")
        if not key:
            if base_url is None or not is_loopback(base_url):
                raise BackendError("no OpenAI API key: set OPENAI_API_KEY, or pass --base-url of a "
                                   "local OpenAI-compatible server (e.g. http://127.0.0.1:8000/v1)")
            key = DUMMY_KEY  # a local server needs no key, but the client insists on one
        self._openai = openai
        # the client's own retries are off: ours count and bound them
        self._client = openai.OpenAI(api_key=key, base_url=base_url, timeout=timeout_s, max_retries=0)
        self.model = model
        self.base_url = base_url
        self.model_id = model if base_url is None else f"{model}@{base_url}"
        self.on_error = on_error
        self.max_retries = max(0, int(max_retries))
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.max_tokens = max_tokens
        # the forms still to try, best first; OpenAI's own API takes no grammar field, and
        # grammar=False (the older option) leaves it out too
        if constrain != "auto":
            candidates = [constrain]
        else:
            candidates = [c for c in CONSTRAINTS
                          if not (c in ("json_object", "grammar") and base_url is None)
                          and not (c == "grammar" and not grammar)]
        self._candidates = candidates if candidates[-1] == "none" else [*candidates, "none"]
        self._answered = False  # a decision came back under ``constraint``
        self._rules = RulesBackend(style=style)
        self._warned: set[str] = set()
        self._grammars: dict[tuple[str, tuple[str, ...]], str] = {}
        self.stats: dict[str, int] = {"calls": 0, "requests": 0, "retries": 0, "errors": 0,
                                      "invalid": 0, "failures": 0, "grammar_rejected": 0,
                                      "constraint_rejected": 0}

    @property
    def constraint(self) -> str:
        """The answer constraint in use: the first form this server has not rejected."""
        return self._candidates[0]

    @property
    def send_grammar(self) -> bool:
        return self.constraint == "grammar"

    def summary(self) -> dict[str, Any]:
        """``stats`` and the constraint form the server answered (None: it was never asked)."""
        return {**self.stats, "constraint": self.constraint if self._answered else None}

    def decide(self, request: DecisionRequest) -> Decision:
        t0 = time.perf_counter()
        self.stats["calls"] += 1
        raw = ""
        try:
            raw = self._chat(request.messages, self._grammar(request.mode, request.allowed),
                             self.max_tokens, schema=decision_schema(request.mode, request.allowed))
            try:
                best, second = parse_answer(raw, request.mode)
            except ParseError as e:
                self.stats["invalid"] += 1
                raise _Fault(f"invalid answer: {e}", raw) from None
            if best not in request.allowed or (second is not None and second not in request.allowed):
                self.stats["invalid"] += 1
                raise _Fault(f"invalid answer: {best if best not in request.allowed else second} "
                             f"is not available here ({', '.join(request.allowed)})", raw)
        except _Fault as fault:
            return self._on_fault(request, fault, t0)
        return Decision(best=best, second=second if request.mode == "two" else None, raw=raw,
                        latency_s=time.perf_counter() - t0)

    def complete(self, messages: list[dict[str, str]], grammar: str | None,
                 max_tokens: int) -> str:
        """Greedy text for a chat (the grammar is sent where the server takes one), retried."""
        self.stats["calls"] += 1
        try:
            return self._chat(messages, grammar, max_tokens)
        except _Fault as fault:
            self.stats["failures"] += 1
            raise CompletionError(f"openai backend at {self.base_url or 'api.openai.com'}: "
                                  f"{fault}") from None

    def _chat(self, messages: list[dict[str, str]], grammar: str | None, max_tokens: int,
              schema: dict[str, Any] | None = None) -> str:
        oa = self._openai
        delay = self.backoff_s
        attempt = 0
        while True:
            # a decision takes the server's constraint; a judge's completion has no schema and
            # sends its grammar while the server has not rejected that field
            form = self.constraint if schema is not None else (
                "grammar" if "grammar" in self._candidates else "none")
            extra = _constraint_body(form, grammar, schema)
            self.stats["requests"] += 1
            try:
                resp = self._client.chat.completions.create(
                    model=self.model, messages=messages, temperature=0.0,
                    max_tokens=max_tokens, extra_body=extra)
            except (oa.APIConnectionError, oa.APIStatusError) as e:
                if (extra is not None and form in self._candidates and len(self._candidates) > 1
                        and _rejects(e, extra)):
                    # the server does not take this form: remember, ask again with the next
                    self._candidates.remove(form)
                    self.stats["constraint_rejected"] += 1
                    self.stats["grammar_rejected"] = int(form == "grammar")
                    log.warning("%s rejected the %s answer constraint (%s); trying %s",
                                self.base_url or "api.openai.com", form, _short(e),
                                self.constraint)
                    continue
                status = getattr(e, "status_code", None)
                if status in _REJECTED:
                    self.stats["errors"] += 1
                    raise _Fault(f"HTTP {status}: {_short(e)}") from None
                transient = status is None or status in _RETRY_STATUS or status >= 500
                if not transient or attempt >= self.max_retries:
                    self.stats["errors"] += 1
                    what = f"HTTP {status}" if status else type(e).__name__
                    raise _Fault(f"{what} after {attempt + 1} attempt(s): {_short(e)}") from None
                attempt += 1
                self.stats["retries"] += 1
                time.sleep(_wait(e, delay, self.backoff_max_s))
                delay *= 2
                continue
            except oa.OpenAIError as e:
                # a body the client cannot read: the answer is unusable, not the server down
                self.stats["invalid"] += 1
                raise _Fault(f"unreadable response: {_short(e)}") from None
            try:
                text = resp.choices[0].message.content or ""
                self._answered = self._answered or schema is not None
                return text
            except (AttributeError, IndexError, TypeError):
                self.stats["invalid"] += 1
                raise _Fault(f"unreadable response: {str(resp)[:80]!r}") from None

    def _grammar(self, mode: str, allowed: tuple[str, ...]) -> str:
        key = (mode, allowed)
        if key not in self._grammars:
            self._grammars[key] = narrow_grammar(read_grammar(mode), allowed)
        return self._grammars[key]

    def _on_fault(self, request: DecisionRequest, fault: _Fault, t0: float) -> Decision:
        self.stats["failures"] += 1
        reason = str(fault)
        kind = reason.split(":", 1)[0]
        if kind not in self._warned:
            self._warned.add(kind)
            log.warning("openai backend: %s (on_error=%s)", reason, self.on_error)
        if self.on_error == "fail":
            raise BackendError(f"openai backend at {self.base_url or 'api.openai.com'}: {reason}")
        if self.on_error == "zero":
            return Decision(best=NO_DECISION, second=None, raw=fault.raw,
                            latency_s=time.perf_counter() - t0, valid=False,
                            extra={"error": reason})
        d = self._rules.decide(request)
        d.valid = False
        d.raw = fault.raw
        d.latency_s = time.perf_counter() - t0
        d.extra.update(error=reason, fallback=self._rules.model_id)
        return d


def _rejects(error: Exception, extra: dict[str, Any]) -> bool:
    """A server's "I do not take that field": HTTP 400/422, or an error that names the field
    (llama-cpp-python's server answers 500 with a validation error for an unknown format)."""
    status = getattr(error, "status_code", None)
    if status in _REJECTED:
        return True
    return status is not None and status >= 500 and any(k in str(error) for k in extra)


def decision_schema(mode: str, allowed: tuple[str, ...]) -> dict[str, Any]:
    """The JSON schema of an answer: ``decision`` (or ``decision1``/``decision2``) an enum of the
    scene's available actions, nothing else."""
    keys = ("decision",) if mode == "one" else ("decision1", "decision2")
    return {"type": "object", "properties": {k: {"type": "string", "enum": list(allowed)}
                                             for k in keys},
            "required": list(keys), "additionalProperties": False}


def _constraint_body(constraint: str, grammar: str | None,
                     schema: dict[str, Any] | None) -> dict[str, Any] | None:
    """The request fields of a constraint form; None where there is nothing to send."""
    if constraint == "json_schema" and schema is not None:
        return {"response_format": {"type": "json_schema", "json_schema": {
            "name": "decision", "strict": True, "schema": schema}}}
    if constraint == "json_object" and schema is not None:
        return {"response_format": {"type": "json_object", "schema": schema}}
    if constraint == "grammar" and grammar is not None:
        return {"grammar": grammar}
    return None


def _wait(error: Exception, delay: float, cap: float) -> float:
    """The backoff delay, or a server's Retry-After when it names one; never above ``cap``."""
    response = getattr(error, "response", None)
    header = response.headers.get("retry-after") if response is not None else None
    try:
        wanted = float(header) if header is not None else delay
    except ValueError:
        wanted = delay
    return max(0.0, min(wanted, cap))


def _short(error: Exception) -> str:
    return " ".join(str(error).split())[:160]
