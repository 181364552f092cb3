"""The fine-tune's example cap: the rare targets are all kept, the common ones cut to the cap."""

from __future__ import annotations

import os
from collections import Counter

import pytest

from offline_llmrl.finetune.data import Example, FinetuneError, cap_examples


def _examples() -> list[Example]:
    out = []
    for variant, counts in (("adapter-default", {"IDLE": 40, "SLOWER": 12, "LANE_LEFT": 3}),
                            ("adapter-aggressive", {"FASTER": 25, "LANE_RIGHT": 2})):
        for action, n in counts.items():
            out += [Example(f"{variant}/{action}/{i}", action + '"}', variant, action)
                    for i in range(n)]
    return out


def test_the_cap_cuts_each_style_and_target_on_its_own_and_keeps_the_rare_ones():
    capped = cap_examples(_examples(), 10, seed=1)
    counts = Counter((e.variant, e.action) for e in capped)
    assert counts == {("adapter-default", "IDLE"): 10, ("adapter-default", "SLOWER"): 10,
                      ("adapter-default", "LANE_LEFT"): 3, ("adapter-aggressive", "FASTER"): 10,
                      ("adapter-aggressive", "LANE_RIGHT"): 2}
    # a seeded draw, in the original order
    assert capped == cap_examples(_examples(), 10, seed=1)
    assert cap_examples(_examples(), 10, seed=2) != capped
    order = [e.context for e in _examples()]
    assert [e.context for e in capped] == sorted((e.context for e in capped), key=order.index)


def test_a_cap_under_one_is_refused():
    with pytest.raises(FinetuneError, match="at least one"):
        cap_examples(_examples(), 0)


def test_bf16_autocast_only_where_the_cpu_multiplies_bf16(tmp_path):
    """bfloat16 autocast is many times slower on a CPU without AMX or AVX512-BF16 (a scalar
    kernel on one thread), so the default turns it on only where the flags show one."""
    from offline_llmrl.finetune.lora import TrainSettings, cpu_has_bf16

    for flags, has in (("fpu sse2 avx2 fma", False), ("avx2 avx512f avx512_bf16", True),
                       ("avx2 amx_tile amx_bf16", True)):
        info = tmp_path / "cpuinfo"
        info.write_text(f"processor\t: 0\nmodel name\t: x\nflags\t\t: {flags}\n\nprocessor\t: 1\n")
        assert cpu_has_bf16(str(info)) is has
    assert cpu_has_bf16(str(tmp_path / "missing")) is False
    assert TrainSettings(bf16=False).bf16 is False and TrainSettings(bf16=True).bf16 is True
    assert TrainSettings().bf16 is cpu_has_bf16()


def test_threads_follow_the_environment_where_none_are_given(monkeypatch):
    """A fine-tune or its check given no thread count takes ``OFFLINE_LLMRL_THREADS`` (one per
    test worker), not a fixed two that oversubscribes the cores under ``pytest -n``."""
    from offline_llmrl.finetune.lora import TrainSettings

    monkeypatch.setenv("OFFLINE_LLMRL_THREADS", "3")
    assert TrainSettings().threads == 3
    assert TrainSettings(threads=5).threads == 5
    monkeypatch.delenv("OFFLINE_LLMRL_THREADS")
    assert TrainSettings().threads == min(2, os.cpu_count() or 1)


MIX = ["highway-fast-v0", "merge-v0", "intersection-v0"]


def test_a_mix_of_envs_shares_the_states_out_and_tags_each_with_its_env():
    """``finetune --envs``: every env gets its share (the first ones the remainder), each state
    is one of its env (intersection-v0 acts with SLOWER, IDLE and FASTER only, and its scene
    has a route), and the draw is seeded."""
    from offline_llmrl.finetune.data import collect_mixed_states

    tagged = collect_mixed_states(8, MIX, seed=2)
    assert Counter(e for e, _ in tagged) == {"highway-fast-v0": 3, "merge-v0": 3,
                                             "intersection-v0": 2}
    for env_id, scene in tagged:
        if env_id == "intersection-v0":
            assert set(scene.available_actions) <= {"SLOWER", "IDLE", "FASTER"}
            assert scene.route is not None and scene.route.junction == "intersection"
        else:
            assert scene.route is None
    assert [s.to_dict() for _, s in tagged] == [
        s.to_dict() for _, s in collect_mixed_states(8, MIX, seed=2)]
    with pytest.raises(FinetuneError, match="at least one env"):
        collect_mixed_states(8, [])


@pytest.mark.parametrize("args, words", [
    (["--envs", "racetrack-v0"], "racetrack-v0 is not a discrete-action highway-env env"),
    (["--envs", "merge-v0", "--task", "judge"], "only --task decide samples states"),
    (["--envs", ",".join(MIX), "--states", "2"], "3 envs need at least as many states"),
])
def test_a_bad_env_mix_is_refused_before_any_work(args, words, tmp_path, capsys):
    from conftest import cli

    out = tmp_path / "adapter"
    assert cli("finetune", *args, "--out", out, "--report", tmp_path / "r.json") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --envs: ") and "\n" not in err and words in err, err
    assert not list(tmp_path.iterdir())  # nothing written


class _CharTokenizer:
    """Characters as token ids: what train_lora needs of a tokenizer (ids and a pad id)."""
    pad_token_id = 0

    def __call__(self, text: str, add_special_tokens: bool = False) -> dict[str, list[int]]:
        return {"input_ids": [1 + ord(c) % 120 for c in text]}


def _tiny_llama():
    """A two-layer Llama, randomly initialised the same way every call: the bundled model's
    architecture (SmolLM2 is a Llama) at a size that trains in milliseconds."""
    import torch
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(123)
    return LlamaForCausalLM(LlamaConfig(vocab_size=128, hidden_size=32, intermediate_size=64,
                                        num_hidden_layers=2, num_attention_heads=4,
                                        num_key_value_heads=2, max_position_embeddings=64))


class _Stopped(Exception):
    pass


@pytest.mark.slow  # imports transformers and peft (10-20 s), which the slow tier has loaded
def test_a_lora_run_stopped_after_a_checkpoint_goes_on_to_the_weights_of_an_unbroken_run(
        tmp_path, monkeypatch):
    """``finetune --work-dir``: a run killed after its checkpoint at step 2 of 4, started again
    on a fresh model, goes on from step 2 and ends with the unbroken run's weights and losses
    (the optimizer's moments and the schedule come back, not only the LoRA weights)."""
    pytest.importorskip("peft", reason="peft is not installed")
    import torch

    from offline_llmrl.finetune import lora

    examples = [Example(f"state {i}: lane {i % 3}, gap {7 * i} m. ", a + '"}', "adapter-default", a)
               for i, a in enumerate(["IDLE", "FASTER", "SLOWER", "LANE_LEFT"] * 2)]
    settings = lora.TrainSettings(lr=1e-2, batch=2, seed=0, threads=1, bf16=False)
    tok = _CharTokenizer()
    whole, ref = lora.train_lora(_tiny_llama(), tok, examples, settings, progress=False)
    assert ref.steps == 4 and ref.resumed_from == 0

    save = lora.save_checkpoint

    def save_then_stop(folder, state):
        save(folder, state)
        if state["step"] == 2:
            raise _Stopped

    work = tmp_path / "work"
    monkeypatch.setattr(lora, "save_checkpoint", save_then_stop)
    with pytest.raises(_Stopped):
        lora.train_lora(_tiny_llama(), tok, examples, settings, progress=False, checkpoint=work,
                        save_every=1)
    monkeypatch.setattr(lora, "save_checkpoint", save)
    assert torch.load(work / lora.CHECKPOINT_FILE, weights_only=False)["step"] == 2
    again, res = lora.train_lora(_tiny_llama(), tok, examples, settings, progress=False,
                                 checkpoint=work, save_every=1)
    assert res.resumed_from == 2 and res.steps == 4
    assert res.losses == pytest.approx(ref.losses, abs=1e-6)
    want = {k: v for k, v in whole.state_dict().items() if "lora_" in k}
    got = {k: v for k, v in again.state_dict().items() if "lora_" in k}
    assert want and want.keys() == got.keys()
    assert all(torch.allclose(want[k], got[k], atol=1e-6) for k in want)
    assert torch.load(work / lora.CHECKPOINT_FILE, weights_only=False)["step"] == 4
    # another run's folder is refused, not mixed in
    with pytest.raises(FinetuneError, match="4 steps over 8 examples, not 2 over 8"):
        lora.train_lora(_tiny_llama(), tok, examples,
                        lora.TrainSettings(lr=1e-2, batch=4, seed=0, threads=1, bf16=False),
                        progress=False, checkpoint=work)


def test_a_work_folder_gives_back_its_states_and_examples_and_refuses_other_settings(tmp_path):
    from offline_llmrl.finetune.data import collect_mixed_states
    from offline_llmrl.finetune.pipeline import WORK_FILE, load_work, save_work

    tagged = collect_mixed_states(4, ["highway-fast-v0", "intersection-v0"], seed=1)
    examples = _examples()[:5]
    key = {"styles": ["adapter-default"], "states": 4, "envs": ["highway-fast-v0",
           "intersection-v0"], "seed": 1, "settings": {"rank": 8, "batch": 8}}
    work = tmp_path / "work"
    assert load_work(work, key) is None
    save_work(work, key, tagged[:3], tagged[3:], examples)
    assert [p.name for p in work.iterdir()] == [WORK_FILE]
    train, held, got = load_work(work, key)
    assert train == tagged[:3] and held == tagged[3:] and got == examples
    # what the look-ahead reads beyond the JSON form comes back too (Scene equality ignores
    # it), so a resumed run's held-out check asks the teacher about the same states
    assert [s.extra for _, s in train + held] == [s.extra for _, s in tagged]
    assert any(s.extra.get("target_speeds") for _, s in tagged)
    from offline_llmrl.finetune.data import make_teachers
    from offline_llmrl.prompts import PromptTemplate

    teacher = make_teachers(["adapter-lookahead-default"], "lookahead")["adapter-lookahead-default"]
    template = PromptTemplate.load("adapter-lookahead-default")
    assert [teacher.decide(template.render(s, "IDLE")).scores for _, s in train + held] == [
        teacher.decide(template.render(s, "IDLE")).scores for _, s in tagged]
    with pytest.raises(FinetuneError, match="another seed .*--work-dir"):
        load_work(work, {**key, "seed": 2})
    with pytest.raises(FinetuneError, match="another settings"):
        load_work(work, {**key, "settings": {"rank": 8, "batch": 4}})


def test_a_work_folder_of_another_run_is_refused_in_one_line_before_any_work(tmp_path, capsys):
    from conftest import cli

    from offline_llmrl.finetune.pipeline import load_work, save_work

    work = tmp_path / "work"
    key = {"styles": ["adapter-default"], "states": 8}
    save_work(work, key, [], [], _examples()[:2])
    before = (work / "run.json").read_bytes()
    out = tmp_path / "adapter"
    assert cli("finetune", "--styles", "default", "--states", "9", "--work-dir", work,
               "--out", out, "--report", tmp_path / "r.json") == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"error: {work}: it holds a fine-tune run with another states (8); "
                   f"pass another --work-dir or remove it"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]
    assert (work / "run.json").read_bytes() == before and load_work(work, key) is not None


def test_the_previous_action_in_a_mixed_examples_prompt_is_one_its_env_acts_with():
    """An intersection state's prompt never says its previous action was a lane change
    (intersection-v0 acts with SLOWER, IDLE, FASTER), as it did when the draw was over the
    five; the straight highway's draw is unchanged."""
    import re

    from offline_llmrl.actions import ACTIONS
    from offline_llmrl.finetune.data import build_examples, collect_mixed_states, env_action_names

    assert env_action_names("intersection-v0") == ("IDLE", "FASTER", "SLOWER")
    assert env_action_names("merge-v0") == ACTIONS
    tagged = collect_mixed_states(24, ["highway-fast-v0", "intersection-v0"], seed=4)
    highway = [s for e, s in tagged if e == "highway-fast-v0"]
    crossing = [s for e, s in tagged if e == "intersection-v0"]

    def chat(messages):
        return "\n".join(m["content"] for m in messages)

    def last_actions(examples):
        return {re.search(r"Last action: (\w+)", ex.context).group(1) for ex in examples}

    own = [env_action_names("intersection-v0")] * len(crossing)
    assert last_actions(build_examples(crossing, ["adapter-default"], chat, seed=4,
                                       actions=own)) <= {"IDLE", "FASTER", "SLOWER"}
    assert last_actions(build_examples(crossing, ["adapter-default"], chat, seed=4)) & {
        "LANE_LEFT", "LANE_RIGHT"}  # the draw over the five
    plain = build_examples(highway, ["adapter-default"], chat, seed=4)
    assert plain == build_examples(highway, ["adapter-default"], chat, seed=4,
                                   actions=[ACTIONS] * len(highway))
    assert last_actions(plain) & {"LANE_LEFT", "LANE_RIGHT"}


@pytest.mark.slow  # a real fine-tune of the bundled model: transformers, peft and llama.cpp
def test_a_mixed_fine_tune_reports_each_envs_agreement_and_skips_the_base_when_told(
        tmp_path, capsys):
    """The whole ``finetune --envs`` path on the bundled model, one step long: the held-out
    probe is counted per env from the same answers, and ``--no-eval-base`` leaves the base
    model's probe out of the report and of the printed table."""
    import json

    from conftest import cli

    from offline_llmrl.models import default_model_path

    if not default_model_path().exists():
        pytest.skip("bundled model not fetched")
    report = tmp_path / "r.json"
    assert cli("finetune", "--teacher", "lookahead", "--styles", "lookahead-default",
               "--envs", "highway-fast-v0,intersection-v0", "--states", "12", "--holdout",
               "0.5", "--max-steps", "1", "--batch", "2", "--verify", "0", "--eval-states", "4",
               "--no-eval-base", "--out", tmp_path / "a", "--report", report) == 0
    res = json.loads(report.read_text())
    assert "eval_base" not in res and "by_group" not in res["eval"]
    by_env = res["eval_by_env"]
    assert sum(r["states"] for r in by_env.values()) == 4
    assert set(by_env) <= {"highway-fast-v0", "intersection-v0"}
    out = capsys.readouterr().out
    assert "adapter-lookahead-default agreement" in out and "(base" not in out
    for env in by_env:
        assert env in out


@pytest.mark.parametrize("args, words", [
    (["--init-adapter", "no-such-adapter.gguf"],
     "--init-adapter: no-such-adapter.gguf not found; pass a LoRA GGUF file or the file name"),
    (["--init-adapter", "highway-135m-mix.gguf", "--rank", "4"],
     "--init-adapter: highway-135m-mix.gguf is LoRA rank 8; pass --rank 8"),
    (["--init-adapter", "highway-135m-mix.gguf", "--alpha", "8"],
     "--init-adapter: highway-135m-mix.gguf was trained with LoRA alpha 16; pass --alpha 16"),
])
def test_an_adapter_to_go_on_from_is_checked_before_any_work(args, words, tmp_path, capsys):
    """The shipped mix adapter is rank 8, alpha 16: another rank or alpha, or a file that is not
    there, is one line and exit 2 before a state is sampled, and nothing is written."""
    from conftest import cli

    from offline_llmrl.models import default_adapter_path

    if default_adapter_path("highway-135m-mix.gguf") is None:
        pytest.skip("no shipped mix adapter in this installation")
    assert cli("finetune", "--teacher", "lookahead", "--styles", "lookahead-default", *args,
               "--work-dir", tmp_path / "work", "--out", tmp_path / "adapter",
               "--report", tmp_path / "r.json") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {words}") and "\n" not in err, err
    assert not list(tmp_path.iterdir())


def test_an_adapter_is_not_a_start_for_the_judge(tmp_path, capsys):
    from conftest import cli

    assert cli("finetune", "--task", "judge", "--init-adapter", "highway-135m-mix.gguf",
               "--out", tmp_path / "adapter") == 2
    assert "only --task decide goes on from an adapter" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
