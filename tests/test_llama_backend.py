"""The llama backend on the real bundled model (fetched by the set-up, never mocked)."""

from __future__ import annotations

import csv
import multiprocessing as mp
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

llama_cpp = pytest.importorskip("llama_cpp", reason="the llama extra is not installed")

from offline_llmrl.backends.llama import LlamaBackend  # noqa: E402
from offline_llmrl.cache import CachedBackend, DecisionCache, cache_key  # noqa: E402
from offline_llmrl.decision import Decision  # noqa: E402
from offline_llmrl.models import SMOLLM2, ModelError, default_model_path, fetch  # noqa: E402
from offline_llmrl.probe import sample_states  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402
from offline_llmrl.training import TrainConfig, train  # noqa: E402

CLI = [sys.executable, "-m", "offline_llmrl.cli"]

pytestmark = pytest.mark.slow  # loads the bundled model or trains: the slow tier


@pytest.fixture(scope="module")
def backend() -> LlamaBackend:
    fetch()
    return LlamaBackend(n_threads=1, adapter="none")


@pytest.fixture(scope="module")
def scenes():
    return sample_states(50, seed=7)


def test_every_set_of_available_actions_gets_a_valid_decision(backend, scenes):
    """One decision per distinct set of available actions among fifty varied scenes (each set
    is its own grammar), and for the first scene of each lane count: every answer is one of
    that scene's actions, in the exact JSON form."""
    template = PromptTemplate.load("compact")
    sets, lanes, asked = set(), set(), []
    for s in scenes:
        if tuple(s.available_actions) not in sets or len(s.lanes) not in lanes:
            asked.append(s)
        sets.add(tuple(s.available_actions))
        lanes.add(len(s.lanes))
    assert len(lanes) >= 3, "the sample should span several lane counts"
    assert len(sets) >= 8, "the sample should give many grammars"
    for s in asked:
        d = backend.decide(template.render(s, "IDLE"))
        assert d.valid and d.best in s.available_actions, (d, s.available_actions)
        assert d.raw == f'{{"decision": "{d.best}"}}'


def test_logits_after_a_held_prefix_are_a_fresh_evaluations_bit_for_bit(backend, scenes):
    """``last_logits_llama`` evaluates only what the KV cache does not hold (the shared system
    prompt is kept from call to call, and a request asked twice is evaluated again only in its
    last tokens); the logits are those of a fresh evaluation of the whole context."""
    from offline_llmrl.finetune.check import last_logits_llama

    llm = backend.llm
    template = PromptTemplate.load("adapter-lookahead-default")
    contexts = [backend.format_chat(template.render(s, "IDLE").messages) for s in scenes[:3]]

    def fresh(context: str) -> np.ndarray:
        llm.reset()
        llm.eval(llm.tokenize(context.encode(), add_bos=False, special=True))
        return np.ctypeslib.as_array(llm._ctx.get_logits(), shape=(llm.n_vocab(),)).copy()

    want = [fresh(c) for c in contexts]
    llm.reset()
    for i in (0, 1, 1, 2, 0):
        got = last_logits_llama(backend, contexts[i])
        assert np.array_equal(got, want[i]), i
    # what the cache holds afterwards is the last context, whole
    assert llm.n_tokens == len(llm.tokenize(contexts[0].encode(), add_bos=False, special=True))


def test_paper_prompt_is_valid_too(backend, scenes):
    template = PromptTemplate.load("default")
    for s in scenes[:3]:
        d = backend.decide(template.render(s, "FASTER"))
        assert d.best in s.available_actions


def test_two_answer_mode_gives_two_actions(backend, scenes):
    template = PromptTemplate.load("compact")
    for s in scenes[:5]:
        d = backend.decide(template.render(s, "IDLE", mode="two"))
        assert d.best in s.available_actions and d.second in s.available_actions
        assert '"decision2"' in d.raw


def _next_logits(backend: LlamaBackend, prompt: str) -> np.ndarray:
    """The logits of the token after ``prompt``, through the backend's own call: it evaluates
    only what the KV state does not already hold."""
    backend._complete(prompt, None, 1)
    llm = backend.llm
    return np.ctypeslib.as_array(llm._ctx.get_logits(), shape=(llm.n_vocab(),)).copy()


def test_kv_reuse_leaves_the_logits_as_a_fresh_evaluation_gives_them(backend, scenes):
    """The answer's logits after a prompt whose fixed prefix comes from the KV state of another
    scene are those of evaluating the whole prompt afresh (an answer from five actions would
    hide most differences)."""
    template = PromptTemplate.load("compact")
    req = template.render(scenes[11], "LANE_LEFT")
    prefill, _ = backend._grammar(req.mode, req.allowed)
    prompt = backend.format_chat(req.messages) + prefill
    backend.llm.reset()
    fresh = _next_logits(backend, prompt)  # nothing reused
    backend.decide(template.render(scenes[12], "IDLE"))
    before = dict(backend.stats)
    reused = _next_logits(backend, prompt)  # the prefix reused from a different scene
    evaluated = backend.stats["prefill_tokens"] - before["prefill_tokens"]
    assert evaluated < 0.7 * (backend.stats["prompt_tokens"] - before["prompt_tokens"])
    assert np.abs(reused - fresh).max() < 1e-3 * np.abs(fresh).max()


def test_fixed_prefix_is_not_evaluated_again(backend, scenes):
    template = PromptTemplate.load("default")
    backend.decide(template.render(scenes[0], "IDLE"))
    before = dict(backend.stats)
    backend.decide(template.render(scenes[1], "IDLE"))
    prompt = backend.stats["prompt_tokens"] - before["prompt_tokens"]
    prefill = backend.stats["prefill_tokens"] - before["prefill_tokens"]
    assert prefill < prompt * 0.7, (prefill, prompt)


class _Counting:
    """The real backend, counting how often it is called."""

    def __init__(self, inner: LlamaBackend) -> None:
        self.inner, self.name, self.model_id, self.calls = inner, inner.name, inner.model_id, 0

    def decide(self, request):
        self.calls += 1
        return self.inner.decide(request)


def test_cache_returns_stored_decision_without_the_model(backend, scenes, tmp_path):
    counting = _Counting(backend)
    cached = CachedBackend(counting, DecisionCache(tmp_path / "c.sqlite"))
    req = PromptTemplate.load("compact").render(scenes[3], "IDLE")
    a = cached.decide(req)
    b = cached.decide(req)
    assert counting.calls == 1
    assert b.cached and not a.cached and a.best == b.best
    # another process sees it too (the cache is shared across runs)
    again = CachedBackend(counting, DecisionCache(tmp_path / "c.sqlite")).decide(req)
    assert again.cached and counting.calls == 1


def _write_then_die(path: str, key: str) -> None:
    cache = DecisionCache(path)
    cache.put(key, "llama", "m", Decision(best="SLOWER", raw="x"))
    os.kill(os.getpid(), signal.SIGKILL)


def test_cache_survives_a_killed_writer(tmp_path, scenes):
    path = tmp_path / "killed.sqlite"
    req = PromptTemplate.load("compact").render(scenes[4], "IDLE")
    key = cache_key("llama", "m", req)
    proc = mp.get_context("spawn").Process(target=_write_then_die, args=(str(path), key))
    proc.start()
    proc.join(60)
    assert proc.exitcode == -signal.SIGKILL
    hit = DecisionCache(path).get(key)
    assert hit is not None and hit.best == "SLOWER"


def _ask(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, "ask", "--backend", "llama", "--no-cache", *args],
                          capture_output=True, text=True, timeout=300)


def test_missing_model_names_models_fetch(tmp_path):
    res = _ask("--model", str(tmp_path / SMOLLM2.file))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "models fetch" in lines[0] and "not found" in lines[0]


def test_corrupt_model_names_models_fetch(tmp_path):
    bad = tmp_path / "broken.gguf"
    bad.write_bytes(b"not a model at all" * 100)
    res = _ask("--model", str(bad))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "models fetch" in lines[0] and "Traceback" not in res.stderr


def test_truncated_gguf_is_one_line_error(tmp_path):
    head = default_model_path().read_bytes()[: 1 << 16]
    bad = tmp_path / "truncated.gguf"
    bad.write_bytes(head)
    with pytest.raises(ModelError, match="models fetch"):
        LlamaBackend(model=bad, adapter="none")


def test_short_llama_training_logs_agreement(tmp_path, monkeypatch):
    """Each episode's ``llm_agreement`` is the share of its steps on which the agent did what
    the model answered for that step."""
    from offline_llmrl.actions import ACTION_NAMES
    from offline_llmrl.rewards.shaping import LLMRewardWrapper

    episodes, steps, step = [], [], LLMRewardWrapper.step

    def recorded(self, action):
        out = step(self, action)
        info = out[-1]
        steps.append(ACTION_NAMES[int(action)] == info["llm_best"])
        if "episode_stats" in info:
            episodes.append(list(steps))
            steps.clear()
        return out

    monkeypatch.setattr(LLMRewardWrapper, "step", recorded)
    cfg = TrainConfig.from_dict(dict(backend="llama", reward="combined", prompt="compact", timesteps=40,
                      hyperparams={"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10,
                                   "buffer_size": 500},
                      backend_options={"adapter": "none"}, progress_bar=False,
                      checkpoint_every=0))
    summary = train(cfg, tmp_path / "run")
    assert summary["timesteps"] == 40
    rows = list(csv.DictReader((tmp_path / "run" / "episodes.csv").open()))
    assert rows, "at least one finished episode"
    agreement = [float(r["llm_agreement"]) for r in rows]
    assert len(episodes) == len(rows)
    assert agreement == pytest.approx([sum(ep) / len(ep) for ep in episodes])
    assert Path(tmp_path / "run" / "model.zip").exists()


def test_a_retrained_adapter_of_the_same_name_and_size_is_not_answered_from_the_old_cache(
        tmp_path, scenes):
    """The cache keys an adapter by its content: LoRA files of one rank have one size, and a
    retrained adapter written over the old file must ask its own model."""
    from offline_llmrl.models import default_judge_adapter_path

    shipped = default_judge_adapter_path()
    if shipped is None:
        pytest.skip("no shipped judge adapter")
    old, new = tmp_path / "old" / "judge.gguf", tmp_path / "new" / "judge.gguf"
    for p in (old, new):
        p.parent.mkdir()
        p.write_bytes(shipped.read_bytes())
    data = bytearray(new.read_bytes())
    data[-2:] = bytes(b ^ 1 for b in data[-2:])  # one weight's low bits: same name, same size
    new.write_bytes(bytes(data))
    a = LlamaBackend(n_threads=1, adapter=old, merged=False)
    b = LlamaBackend(n_threads=1, adapter=new, merged=False)
    assert old.stat().st_size == new.stat().st_size and a.model_id != b.model_id
    cache = DecisionCache(tmp_path / "cache.sqlite")
    req = PromptTemplate.load("compact").render(scenes[0], "IDLE")
    CachedBackend(a, cache).decide(req)
    assert CachedBackend(a, cache).lookup(req) is not None
    assert CachedBackend(b, cache).lookup(req) is None


def test_threads_default_from_the_environment(monkeypatch):
    """``OFFLINE_LLMRL_THREADS`` sets llama.cpp's threads where none are given (the test
    workers run one each); a bad value is one line naming the fix."""
    from offline_llmrl.backends.base import BackendError
    from offline_llmrl.backends.llama import default_threads

    monkeypatch.setenv("OFFLINE_LLMRL_THREADS", "1")
    backend = LlamaBackend(default_model_path())
    assert backend.llm.n_threads == 1 == default_threads()
    monkeypatch.setenv("OFFLINE_LLMRL_THREADS", "3")
    assert default_threads() == 3
    monkeypatch.setenv("OFFLINE_LLMRL_THREADS", "two")
    with pytest.raises(BackendError, match="OFFLINE_LLMRL_THREADS='two' is not a thread count"):
        default_threads()
    monkeypatch.delenv("OFFLINE_LLMRL_THREADS")
    assert default_threads() == min(2, os.cpu_count() or 1)
