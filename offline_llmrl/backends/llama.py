"""A local GGUF model through llama-cpp-python, with the answer constrained by a grammar.

Speed comes from three things: the fixed prompt prefix comes first, so llama.cpp keeps its KV
state from one call to the next and evaluates only the scene; the answer's JSON prefix is
pre-filled, so only the action name is generated; the grammar allows only available actions.
``n_gpu_layers`` puts that many layers on the GPU (-1: all) with a CUDA build of
llama-cpp-python (``OFFLINE_LLMRL_CUDA=1 bash scripts/setup.sh``); a CPU build ignores it.
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from pathlib import Path
from typing import Any

from offline_llmrl.backends.base import BackendError, CompletionError
from offline_llmrl.decision import Decision, DecisionRequest, answer_grammar, parse_answer
from offline_llmrl.merge import find_merged
from offline_llmrl.models import (
    ModelError,
    adapter_by_name,
    check_gguf,
    default_adapter_path,
    default_model_path,
    file_digest,
)


def model_identity(path: Path, lora: Path | None = None, merged: bool = False,
                   reasoning_tokens: int = 0) -> str:
    """The model a llama backend answers with, by content: the base file's and the adapter's
    sha256 (a model re-exported, or an adapter retrained, under the same name and size is
    another model, with its own decision cache and reward student)."""
    return f"{path.name}:{file_digest(path)[:12]}" + (
        f"+{lora.name}:{file_digest(lora)[:12]}" if lora else "") + (
        "+merged" if merged else "") + (
        f"+reasoning{reasoning_tokens}" if reasoning_tokens else "")


def default_threads() -> int:
    """llama.cpp's threads when none are given: ``OFFLINE_LLMRL_THREADS``, else up to 2."""
    env = os.environ.get("OFFLINE_LLMRL_THREADS", "").strip()
    if env:
        if not env.isdigit() or int(env) < 1:
            raise BackendError(f"OFFLINE_LLMRL_THREADS={env!r} is not a thread count; "
                               "set it to a whole number of at least 1, or unset it")
        return int(env)
    return min(2, os.cpu_count() or 1)


class LlamaBackend:
    """``llama_cpp.Llama`` with native ``LlamaGrammar``; greedy, seeded, deterministic."""

    name = "llama"
    options = ("model", "n_threads", "n_ctx", "n_batch", "seed", "adapter", "reasoning_tokens",
               "merged", "n_gpu_layers")
    overlaps = True  # decide() waits outside the GIL: worth a worker thread

    def __init__(self, model: str | Path | None = None, n_threads: int | None = None,
                 n_ctx: int = 2048, n_batch: int = 512, seed: int = 0,
                 adapter: str | Path | None = None, reasoning_tokens: int = 0,
                 grammar_dir: Path | None = None, verbose: bool = False,
                 merged: bool = True, n_gpu_layers: int = 0) -> None:
        check_gpu_layers(n_gpu_layers)
        try:
            from llama_cpp import Llama, llama_supports_gpu_offload
            from llama_cpp.llama_chat_format import Jinja2ChatFormatter
        except ImportError:
            raise BackendError("llama-cpp-python is not installed; run `bash scripts/setup.sh` "
                               "(builds the llama extra with portable CPU flags)") from None
        path = Path(model) if model else default_model_path()
        check_gguf(path)
        lora = _resolve_adapter(adapter, path)
        self.model_path, self.adapter_path = path, lora
        # `models merge` (run by `models fetch` for the shipped adapter) folds the adapter into
        # the base once; llama.cpp then runs no adapter matmuls
        self.merged_path = find_merged(path, lora) if lora and merged else None
        load, lora_arg = (self.merged_path, None) if self.merged_path else (path, lora)
        self.reasoning_tokens = reasoning_tokens
        self.grammar_dir = grammar_dir
        threads = n_threads or default_threads()
        # the layers llama.cpp puts on the GPU (-1: all); a CPU build takes the option and runs
        # every layer on the CPU, with the same answers
        self.n_gpu_layers = n_gpu_layers
        self.gpu_offload = bool(n_gpu_layers) and bool(llama_supports_gpu_offload())
        if n_gpu_layers and not self.gpu_offload:
            warnings.warn(f"n_gpu_layers={n_gpu_layers}: this llama-cpp-python build has no GPU "
                          "offload, every layer runs on the CPU (a CUDA build: "
                          "OFFLINE_LLMRL_CUDA=1 bash scripts/setup.sh)", stacklevel=2)
        try:
            self.llm = Llama(model_path=str(load), n_ctx=n_ctx, n_batch=n_batch, n_threads=threads,
                             n_threads_batch=threads, seed=seed, verbose=verbose,
                             lora_path=str(lora_arg) if lora_arg else None,
                             n_gpu_layers=n_gpu_layers)
        except (ValueError, RuntimeError) as e:
            raise ModelError(f"could not load {load} ({e}); the file may be corrupt: "
                             "run `offline-llmrl models fetch`") from None
        meta = self.llm.metadata
        template = meta.get("tokenizer.chat_template")
        if not template:
            raise ModelError(f"{path} has no chat template in its GGUF metadata; use an instruct model")
        self._formatter = Jinja2ChatFormatter(
            template=template,
            eos_token=self.llm.detokenize([self.llm.token_eos()]).decode(errors="ignore"),
            bos_token=self.llm.detokenize([self.llm.token_bos()]).decode(errors="ignore"),
        )
        self.model_id = model_identity(path, lora, bool(self.merged_path), reasoning_tokens)
        self._grammars: dict[tuple[str, tuple[str, ...]], tuple[str, Any]] = {}
        self._text_grammars: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.stats = {"calls": 0, "prompt_tokens": 0, "prefill_tokens": 0, "generated_tokens": 0}

    def _grammar(self, mode: str, allowed: tuple[str, ...]) -> tuple[str, Any]:
        key = (mode, allowed)
        if key not in self._grammars:
            from llama_cpp import LlamaGrammar

            prefill, gbnf = answer_grammar(mode, allowed, self.grammar_dir)
            self._grammars[key] = (prefill, LlamaGrammar.from_string(gbnf, verbose=False))
        return self._grammars[key]

    def format_chat(self, messages: list[dict[str, str]]) -> str:
        return self._formatter(messages=messages).prompt

    def decide(self, request: DecisionRequest) -> Decision:
        t0 = time.perf_counter()
        prefill, grammar = self._grammar(request.mode, request.allowed)
        prompt = self.format_chat(request.messages)
        with self._lock:
            reasoning = ""
            if self.reasoning_tokens > 0:
                reasoning = self._complete(prompt + "Reasoning:", None, self.reasoning_tokens,
                                           stop=["\n\n", "Final"])
                prompt = prompt + "Reasoning:" + reasoning + "\nFinal Answer: "
            text = self._complete(prompt + prefill, grammar, 16)
        raw = prefill + text
        best, second = parse_answer(raw, request.mode)
        return Decision(best=best, second=second, raw=raw, latency_s=time.perf_counter() - t0,
                        extra={"reasoning": reasoning} if reasoning else {})

    def complete(self, messages: list[dict[str, str]], grammar: str | None,
                 max_tokens: int) -> str:
        """Free or grammar-constrained greedy text after the chat prompt (the judge's verdict)."""
        compiled = None
        if grammar is not None:
            from llama_cpp import LlamaGrammar

            if grammar not in self._text_grammars:
                self._text_grammars[grammar] = LlamaGrammar.from_string(grammar, verbose=False)
            compiled = self._text_grammars[grammar]
        try:
            with self._lock:
                return self._complete(self.format_chat(messages), compiled, max_tokens)
        except ValueError as e:
            # llama.cpp says "Requested tokens exceed context window"; name the fix instead
            raise CompletionError(f"llama: {str(e).splitlines()[0]}; the prompt is too long for "
                                  f"n_ctx={self.llm.n_ctx()}, pass a larger --n-ctx") from None

    def close(self) -> None:
        """Free the model now rather than at garbage collection."""
        self.llm.close()

    def _complete(self, prompt: str, grammar: Any, max_tokens: int,
                  stop: list[str] | None = None) -> str:
        tokens = self.llm.tokenize(prompt.encode(), add_bos=False, special=True)
        reused = _common_prefix(self.llm._input_ids.tolist(), tokens)
        self.stats["calls"] += 1
        self.stats["prompt_tokens"] += len(tokens)
        self.stats["prefill_tokens"] += len(tokens) - min(reused, len(tokens) - 1)
        out = self.llm.create_completion(tokens, max_tokens=max_tokens, temperature=0.0, top_k=1,
                                         grammar=grammar, stop=stop or [])
        self.stats["generated_tokens"] += out["usage"]["completion_tokens"]
        return out["choices"][0]["text"]


def check_gpu_layers(n_gpu_layers: Any) -> int:
    """``n_gpu_layers`` is a whole number of layers, or -1 for every layer."""
    if isinstance(n_gpu_layers, bool) or not isinstance(n_gpu_layers, int) or n_gpu_layers < -1:
        raise BackendError(f"the llama backend's n_gpu_layers is a number of layers >= 0, or -1 "
                           f"for all of them; got {n_gpu_layers!r}")
    return n_gpu_layers


def _common_prefix(a: list[int], b: list[int]) -> int:
    n = 0
    for x, y in zip(a, b, strict=False):
        if x != y:
            break
        n += 1
    return n


def resolve_model(model: str | Path | None = None, adapter: str | Path | None = None
                  ) -> tuple[Path, Path | None]:
    """What llama.cpp loads for ``model`` and ``adapter`` as the backend reads them: the merged
    file where ``models merge`` built one (and no adapter), else the base and the adapter."""
    path = Path(model) if model else default_model_path()
    check_gguf(path)
    lora = _resolve_adapter(adapter, path)
    merged = find_merged(path, lora) if lora else None
    return (merged, None) if merged else (path, lora)


def _resolve_adapter(adapter: str | Path | None, model: Path) -> Path | None:
    """``None``: the shipped adapter when the model is the bundled base and it exists."""
    if adapter is not None and str(adapter) == "none":
        return None
    if adapter is None:
        shipped = default_adapter_path()
        if shipped is not None and model.resolve() == default_model_path().resolve():
            return shipped
        return None
    path = adapter_by_name(adapter)  # a shipped adapter may be named by its file
    if not path.exists():
        raise ModelError(f"adapter file {path} not found; pass --adapter none, a LoRA GGUF "
                         "or the file name of a shipped adapter (models/adapters/)")
    check_gguf(path)
    return path
