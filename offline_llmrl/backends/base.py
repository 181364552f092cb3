"""What every backend is: a class with a name, the options it takes, and two calls.

``decide`` answers a driving decision; ``complete`` answers a chat under a GBNF grammar (the
episode judge's Yes/No). The registry in ``backends/__init__.py`` maps ``--backend`` names to
the classes.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Protocol

from offline_llmrl.decision import Decision, DecisionRequest
from offline_llmrl.errors import OfflineLLMRLError

ON_ERROR = ("fallback", "zero", "fail")  # what a backend does with a call that gave no answer


class BackendError(OfflineLLMRLError):
    """A backend that cannot run; the message names the fix."""


class CompletionError(BackendError):
    """A ``complete`` call that gave no usable text (after the backend's own retries)."""


class Backend(Protocol):
    name: ClassVar[str]
    options: ClassVar[tuple[str, ...]]  # the keyword options a run's config may set
    model_id: str

    def decide(self, request: DecisionRequest) -> Decision: ...

    def complete(self, messages: list[dict[str, str]], grammar: str | None,
                 max_tokens: int) -> str: ...


def check_on_error(on_error: str) -> str:
    if on_error not in ON_ERROR:
        raise BackendError(f"unknown on_error {on_error!r}; choose one of {', '.join(ON_ERROR)}")
    return on_error


POSITIVE = ("n_threads", "n_ctx", "n_batch", "max_tokens", "max_new_tokens", "timeout_s")
FLOORS = {"n_gpu_layers": (-1, "at least -1 (-1: every layer)")}  # the ones that may be below 0


def check_options(name: str, allowed: tuple[str, ...], options: dict[str, Any]) -> None:
    """An option the backend does not take is an error naming the ones it does; numbers are
    finite and not negative (counts, sizes and timeouts above zero; ``FLOORS`` below 0)."""
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        takes = ", ".join(allowed) if allowed else "no options"
        raise BackendError(f"the {name} backend takes no option {unknown[0]!r} (it takes: {takes})")
    for key, value in options.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        low, floor = FLOORS.get(key, (0, "above 0" if key in POSITIVE else "at least 0"))
        if not math.isfinite(value) or value < low or (key in POSITIVE and value == 0):
            raise BackendError(f"the {name} backend's {key} must be a number {floor}, got {value}")
