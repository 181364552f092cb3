"""Backends: one file each behind one small protocol; ``make_backend`` maps names to classes."""

from __future__ import annotations

from typing import Any, Protocol

from offline_llmrl.decision import Decision, DecisionRequest

BACKENDS = ("none", "rules", "llama", "openai", "transformers")


class Backend(Protocol):
    name: str
    model_id: str

    def decide(self, request: DecisionRequest) -> Decision: ...


class BackendError(RuntimeError):
    """A backend that cannot run; the message names the fix."""


def make_backend(name: str, **options: Any) -> Backend | None:
    """``none`` gives ``None`` (env reward only); other names build their backend."""
    if name == "none":
        return None
    if name == "rules":
        from offline_llmrl.backends.rules import RulesBackend

        return RulesBackend(style=options.get("style", "default"))
    if name == "llama":
        from offline_llmrl.backends.llama import LlamaBackend

        return LlamaBackend(**{k: v for k, v in options.items() if k != "style"})
    if name == "openai":
        from offline_llmrl.backends.openai_chat import OpenAIBackend

        # no api_key here: options are written to the run's config.yml
        keys = ("model", "base_url", "timeout_s", "on_error", "max_retries", "backoff_s",
                "backoff_max_s", "max_tokens", "grammar", "style")
        return OpenAIBackend(**{k: v for k, v in options.items() if k in keys})
    if name == "transformers":
        from offline_llmrl.backends.transformers_hf import TransformersBackend

        keys = ("model", "n_threads", "max_new_tokens", "constrain", "dtype")
        return TransformersBackend(**{k: v for k, v in options.items() if k in keys})
    raise BackendError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
