"""The transformers backend on the bundled GGUF: valid decisions in both modes on varied scenes,
and the same answers as llama.cpp gives on the same prompts and weights."""

from __future__ import annotations

import copy
import importlib.util
import os
import random
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # before anything imports huggingface_hub

from offline_llmrl.actions import ACTION_NAMES  # noqa: E402
from offline_llmrl.backends.transformers_hf import (  # noqa: E402
    TransformersBackend,
    expand,
    parse_gbnf,
    to_regex,
)
from offline_llmrl.decision import DecisionRequest, read_grammar  # noqa: E402
from offline_llmrl.env import make_raw_env  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402
from offline_llmrl.scene import Scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "SmolLM2-135M-Instruct.Q4_1.gguf"
MISSING = [m for m in ("torch", "transformers", "accelerate", "gguf")
           if importlib.util.find_spec(m) is None]
needs_model = pytest.mark.skipif(
    bool(MISSING) or not MODEL.exists(),
    reason=f"needs {', '.join(MISSING + ([] if MODEL.exists() else [str(MODEL)]))}")
N_SCENES = 10
MODES = ("one", "two")
PROMPT = "compact"  # the small-model prompt: its scene costs a third of the paper's tokens
# measured: the best action agrees on 20/20, the whole two-answer reply on 19/20 (the GGUF's
# weights de-quantised in transformers vs llama.cpp's quantised kernels); floors a little below
AGREE_BEST, AGREE_EXACT = 0.9, 0.8

pytestmark = pytest.mark.slow  # loads the bundled model or trains: the slow tier


def varied_requests(n: int = N_SCENES, seed: int = 0) -> list[tuple[Scene, str | None]]:
    """Scenes from short seeded rollouts over lane counts and traffic densities."""
    rng = random.Random(seed)
    out: list[tuple[Scene, str | None]] = []
    for i in range(n):
        lanes, density = (2, 3, 4)[i % 3], (1.0, 2.0)[i % 2]
        env = make_raw_env("highway-fast-v0", {"lanes_count": lanes, "vehicles_density": density})
        env.reset(seed=rng.randrange(1 << 20))
        last = None
        for _ in range(rng.randrange(6)):
            a = rng.randrange(5)
            _, _, term, trunc, _ = env.step(a)
            last = ACTION_NAMES[a]
            if term or trunc:
                env.reset(seed=rng.randrange(1 << 20))
                last = None
        out.append((Scene.from_env(env), last))
        env.close()
    return out


@pytest.fixture(scope="module")
def requests() -> dict[str, list[DecisionRequest]]:
    template = PromptTemplate.load(PROMPT)
    scenes = varied_requests()
    return {mode: [template.render(s, last, mode) for s, last in scenes] for mode in MODES}


@pytest.fixture(scope="module")
def hf() -> TransformersBackend:
    return TransformersBackend(model=MODEL)


@pytest.fixture(scope="module")
def hf_decisions(hf: TransformersBackend, requests: dict[str, list[DecisionRequest]]
                 ) -> dict[str, list[Any]]:
    return {mode: [hf.decide(r) for r in reqs] for mode, reqs in requests.items()}


def test_grammar_subset_to_regex_and_answers() -> None:
    rules = parse_gbnf(read_grammar("two"))
    rx = to_regex(rules["root"], rules)
    assert rx.startswith(r'\{"decision1":') and rx.count("LANE_LEFT") == 2
    rules = parse_gbnf('root ::= "a" ( "b" | "c" "d" ) x?\nx ::= "!"')
    assert to_regex(rules["root"], rules) == "a(?:b|cd)(?:!)?"
    assert sorted(expand(rules["root"], rules)) == ["ab", "ab!", "acd", "acd!"]
    with pytest.raises(ValueError, match=r"rule 'root' has an unmatched '\)'"):
        parse_gbnf('root ::= "a" )')


@needs_model
@pytest.mark.parametrize("mode", MODES)
def test_decisions_are_valid(hf_decisions: dict[str, list[Any]],
                             requests: dict[str, list[DecisionRequest]], mode: str) -> None:
    for req, d in zip(requests[mode], hf_decisions[mode], strict=True):
        assert d.valid, d.raw
        assert d.best in req.allowed, (d.raw, req.allowed)
        if mode == "two":
            assert d.second in req.allowed
        else:
            assert d.second is None


@needs_model
def test_scoring_without_outlines(hf: TransformersBackend,
                                  requests: dict[str, list[DecisionRequest]]) -> None:
    scorer = copy.copy(hf)  # same loaded model, the other constraint
    scorer.constrain, scorer._answers = "scores", {}
    for mode in MODES:
        req = requests[mode][0]
        d = scorer.decide(req)
        assert d.valid and d.best in req.allowed and set(d.scores or {}) == set(req.allowed)
        assert d.scores[d.best] == max(d.scores.values())


@needs_model
def test_a_gguf_is_dequantised_once_and_the_kept_folder_holds_its_weights(hf) -> None:
    """The first load de-quantises the GGUF into ``models/hf/``; a second backend loads that
    folder (nothing is written again) and is the same model; the folder's token embedding is
    the GGUF's, de-quantised by gguf itself."""
    import numpy as np
    import torch
    from gguf import GGUFReader
    from gguf.quants import dequantize

    from offline_llmrl.models import dequantized_folder, file_digest, models_dir

    folder = dequantized_folder(MODEL)
    assert folder.parent == models_dir() / "hf"
    assert folder.name == f"{MODEL.stem}-{file_digest(MODEL)[:12]}"
    written = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    assert "config.json" in written and "tokenizer.json" in written
    again = TransformersBackend(model=MODEL)
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == written
    assert again.model_id == hf.model_id
    embd = next(t for t in GGUFReader(str(MODEL)).tensors if t.name == "token_embd.weight")
    got = again.model.get_input_embeddings().weight.detach()
    want = dequantize(embd.data, embd.tensor_type).reshape(got.shape)
    assert torch.equal(got, torch.from_numpy(np.ascontiguousarray(want, dtype=np.float32)))


def test_within_gguf_parsed_once_each_file_is_parsed_once_and_gguf_is_restored(tmp_path):
    """What ``dequantized_folder`` loads under: every ``gguf.GGUFReader`` of one file, however
    the path is written, is the one parsed reader, and the tensor-name map is built once per
    architecture and depth; on leaving, gguf's own names are back and parse anew."""
    import numpy as np

    gguf = pytest.importorskip("gguf")
    from offline_llmrl.models import gguf_parsed_once

    path = tmp_path / "tiny.gguf"
    w = gguf.GGUFWriter(str(path), "llama")
    w.add_block_count(2)
    w.add_tensor("token_embd.weight", np.arange(12, dtype=np.float32).reshape(4, 3))
    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()
    reader_cls, name_map = gguf.GGUFReader, gguf.get_tensor_name_map
    with gguf_parsed_once():
        first = gguf.GGUFReader(path)
        assert isinstance(first, reader_cls)
        assert gguf.GGUFReader(str(path)) is first
        assert gguf.GGUFReader(os.path.relpath(path)) is first
        assert [t.name for t in first.tensors] == ["token_embd.weight"]
        names = gguf.get_tensor_name_map(gguf.MODEL_ARCH.LLAMA, 2)
        assert gguf.get_tensor_name_map(gguf.MODEL_ARCH.LLAMA, 2) is names
        assert gguf.get_tensor_name_map(gguf.MODEL_ARCH.LLAMA, 3) is not names
    assert (gguf.GGUFReader, gguf.get_tensor_name_map) == (reader_cls, name_map)
    assert gguf.GGUFReader(path) is not gguf.GGUFReader(path)


@needs_model
def test_local_hf_folder(hf: TransformersBackend, tmp_path: Path,
                         requests: dict[str, list[DecisionRequest]]) -> None:
    import torch
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(0)
    cfg = LlamaConfig(vocab_size=len(hf.tokenizer), hidden_size=16, intermediate_size=32,
                      num_hidden_layers=1, num_attention_heads=2, num_key_value_heads=2)
    LlamaForCausalLM(cfg).save_pretrained(tmp_path)
    hf.tokenizer.save_pretrained(tmp_path)
    tiny = TransformersBackend(model=tmp_path, max_new_tokens=16)
    # random weights, yet the constraint still gives a well-formed, available answer
    req = requests["one"][1]
    d = tiny.decide(req)
    assert d.valid and d.best in req.allowed


def _llama_decider():
    """The project's llama backend if it is there, else plain llama_cpp with the same grammar."""
    try:
        from offline_llmrl.backends.llama import LlamaBackend

        # no LoRA adapter: the same weights as transformers loads; one thread: cores are shared
        return "LlamaBackend", LlamaBackend(model=MODEL, adapter="none", n_threads=1).decide
    except ImportError:
        pass
    from llama_cpp import Llama, LlamaGrammar

    from offline_llmrl.backends.openai_chat import narrow_grammar
    from offline_llmrl.decision import Decision, parse_answer

    llm = Llama(model_path=str(MODEL), n_ctx=2048, n_threads=1, seed=0, verbose=False)

    def decide(req: DecisionRequest) -> Decision:
        grammar = LlamaGrammar.from_string(narrow_grammar(read_grammar(req.mode), req.allowed),
                                           verbose=False)
        out = llm.create_chat_completion(req.messages, grammar=grammar, temperature=0.0,
                                         max_tokens=32)
        text = out["choices"][0]["message"]["content"]
        best, second = parse_answer(text, req.mode)
        return Decision(best=best, second=second, raw=text)

    return "llama_cpp", decide


@needs_model
@pytest.mark.llama
@pytest.mark.skipif(importlib.util.find_spec("llama_cpp") is None, reason="needs llama-cpp-python")
def test_agreement_with_llama(hf_decisions: dict[str, list[Any]],
                              requests: dict[str, list[DecisionRequest]],
                              record_property: Any, capsys: pytest.CaptureFixture) -> None:
    which, decide = _llama_decider()
    same_best = same_pair = total = 0
    for mode in MODES:
        for req, h in zip(requests[mode], hf_decisions[mode], strict=True):
            ll = decide(req)
            total += 1
            same_best += ll.best == h.best
            same_pair += (ll.best, ll.second) == (h.best, h.second)
    spread = Counter(d.best for ds in hf_decisions.values() for d in ds)
    record_property("agreement_best", same_best / total)
    record_property("agreement_exact", same_pair / total)
    with capsys.disabled():
        print(f"\ntransformers vs {which}: best action agrees on {same_best}/{total}, "
              f"whole answer on {same_pair}/{total} ({N_SCENES} scenes x {len(MODES)} modes; "
              f"transformers' best answers: {dict(spread)})")
    # the scenes call for different actions, so a backend that ignored them would not agree
    assert len(spread) >= 2, spread
    assert same_best / total >= AGREE_BEST, (same_best, total)
    assert same_pair / total >= AGREE_EXACT, (same_pair, total)


@needs_model
def test_the_judge_completes_under_the_yes_no_grammar(hf: TransformersBackend) -> None:
    """The transformers backend judges too: one LLM judge over it, an answer of Yes or No."""
    from offline_llmrl.rewards.episode import Episode
    from offline_llmrl.rewards.episode_text import describe_episode
    from offline_llmrl.rewards.judges import LLMJudge
    from offline_llmrl.rewards.objectives import Objective, read_yes_no_grammar

    ep = Episode(dt=1.0, lanes_count=3, start_lane=1, start_speed=25.0)
    msgs = Objective.load("conservative").messages(describe_episode(ep))
    scorer = copy.copy(hf)
    scorer.constrain, scorer._answers = "scores", {}
    for backend in (hf, scorer):
        text = backend.complete(msgs, read_yes_no_grammar(), 4)
        assert text in ("Yes", "No")
        v = LLMJudge(backend).judge(ep, msgs)
        assert v.valid and v.raw == text and v.judge.startswith("transformers-SmolLM2")
