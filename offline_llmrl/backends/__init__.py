"""Backends: one file each behind one small protocol (``base.py``); this registry maps names to classes.

Adding a backend: write its class (``name``, ``options``, ``decide``, ``complete``) in a file of
its own and add it to ``REGISTRY``.
"""

from __future__ import annotations

import inspect
from typing import Any

from offline_llmrl.backends.base import Backend, BackendError, CompletionError, check_options
from offline_llmrl.backends.llama import LlamaBackend
from offline_llmrl.backends.lookahead import LookaheadBackend
from offline_llmrl.backends.openai_chat import OpenAIBackend
from offline_llmrl.backends.rules import RulesBackend
from offline_llmrl.backends.transformers_hf import TransformersBackend

NONE = "none"  # no backend: the env reward only
REGISTRY: dict[str, type] = {c.name: c for c in (RulesBackend, LookaheadBackend, LlamaBackend,
                                                 OpenAIBackend, TransformersBackend)}
BACKENDS = (NONE, *REGISTRY)
# the ones that run a language model (cached, amortized, can judge); the others are rules that
# read the scene and answer in microseconds
LLM_BACKENDS = tuple(n for n, c in REGISTRY.items() if getattr(c, "language_model", True))
RULE_BACKENDS = tuple(n for n in REGISTRY if n not in LLM_BACKENDS)

__all__ = ["BACKENDS", "LLM_BACKENDS", "NONE", "REGISTRY", "RULE_BACKENDS", "Backend", "BackendError",
           "CompletionError", "backend_class", "backend_from_name"]


def backend_class(name: str) -> type:
    try:
        return REGISTRY[name]
    except KeyError:
        raise BackendError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}") from None


def backend_from_name(name: str, style: str = "default", **options: Any) -> Backend | None:
    """The registry's class for ``name``, built bare: ``none`` gives ``None`` (env reward only).

    No prompt, cache or amortization: ``offline_llmrl.make_backend`` builds a backend as
    ``train`` does, and calls this.

    ``style`` is the prompt's driving style (the rules a backend falls back on); ``options``
    are the run's backend options, checked against the class's own list.
    """
    if name == NONE:
        if options:
            raise BackendError(f"--backend none takes no backend options, got {sorted(options)[0]!r}")
        return None
    cls = backend_class(name)
    check_options(name, cls.options, options)
    if "style" in inspect.signature(cls).parameters:
        options["style"] = style
    return cls(**options)
