"""LoRA fine-tuning on the rules teacher: a tiny run exports an adapter llama.cpp applies, and the
shipped adapter agrees with its teachers on fresh states."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("llama_cpp", reason="the llama extra is not installed")
pytest.importorskip("peft", reason="peft is not installed")

from offline_llmrl.backends.llama import LlamaBackend  # noqa: E402
from offline_llmrl.finetune.check import agreement, last_logits_hf, last_logits_llama  # noqa: E402
from offline_llmrl.finetune.data import (  # noqa: E402
    ADAPTER_VARIANTS,
    HOLDOUT_SEED,
    FinetuneError,
    build_examples,
    collect_states,
    make_teachers,
    prefill_for,
    split_states,
    teacher_style,
    variant_for,
)
from offline_llmrl.finetune.export import export_adapter, export_hf  # noqa: E402
from offline_llmrl.finetune.lora import TrainSettings, load_hf, train_lora  # noqa: E402
from offline_llmrl.models import (  # noqa: E402
    ADAPTER_FILE,
    RULES_ADAPTER_FILE,
    default_adapter_path,
    default_model_path,
)
from offline_llmrl.probe import sample_states  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402

# measured 0.87, 0.93, 0.93 on sample_states(30, HOLDOUT_SEED); the floors sit a little below
SHIPPED_FLOOR = {"adapter-default": 0.8, "adapter-conservative": 0.85, "adapter-aggressive": 0.85}
# where the conservative and aggressive teachers disagree (9 of those 30 states), the student's
# answers under the two prompts differ on 8 of 9
STYLE_SPLIT_FLOOR = 0.75

pytestmark = pytest.mark.slow  # loads the bundled model or trains: the slow tier


def test_adapter_variants_map_to_rules_styles():
    for variant, style in ADAPTER_VARIANTS.items():
        assert teacher_style(variant) == style
        lookahead = variant.startswith("adapter-lookahead-")
        assert variant_for(f"lookahead-{style}" if lookahead else style) == variant
        t = PromptTemplate.load(variant)
        assert t.scene_format == ("lookahead" if lookahead else "compact")
        assert style in t.parts["rules"]


def test_split_is_by_state_and_seeded():
    scenes = list(range(50))
    a, b = split_states(scenes, 0.2, seed=3)
    assert len(b) == 10 and not set(a) & set(b)
    assert split_states(scenes, 0.2, seed=3) == (a, b)


def test_tiny_finetune_exports_an_adapter_llama_applies(tmp_path):
    model = default_model_path()
    if not model.exists():
        pytest.skip("bundled model not fetched")
    scenes = collect_states(6, seed=1)
    plain = LlamaBackend(model, adapter="none")
    variants = ["adapter-conservative", "adapter-aggressive"]
    examples = build_examples(scenes, variants, plain.format_chat, seed=1)
    assert all(ex.context.endswith(prefill_for(("IDLE",))) for ex in examples)
    hf, tok = load_hf(model)
    settings = TrainSettings(lr=5e-3, batch=2, max_steps=2, seed=1)
    peft_model, result = train_lora(hf, tok, examples, settings, progress=False)
    assert result.steps == 2 and all(np.isfinite(result.losses))
    out = export_adapter(peft_model, model, tmp_path / "tiny.gguf", settings.alpha)
    assert out.stat().st_size < 20_000_000
    tuned = LlamaBackend(model, adapter=out)
    assert tuned.adapter_path == out
    ctx = examples[0].context
    moved = np.abs(last_logits_llama(tuned, ctx) - last_logits_llama(plain, ctx)).max()
    assert moved > 1e-2
    request = PromptTemplate.load(variants[0]).render(scenes[0], "IDLE")
    assert tuned.decide(request).best in scenes[0].available_actions
    # the same weights, folded, as a folder the transformers backend loads
    want = last_logits_hf(peft_model, tok, ctx)
    folder = export_hf(peft_model, tok, tmp_path / "hf", dtype="float32")
    from offline_llmrl.backends.transformers_hf import TransformersBackend

    hf_backend = TransformersBackend(folder, constrain="scores")
    got = last_logits_hf(hf_backend.model, hf_backend.tokenizer, ctx)
    assert np.abs(got - want).max() < 1e-2
    assert hf_backend.decide(request).best in scenes[0].available_actions


def test_shipped_adapter_agrees_with_its_teachers_and_reads_the_style():
    """The rules-taught adapter, on the adapter-<style> prompts it learned."""
    adapter = default_adapter_path(RULES_ADAPTER_FILE)
    if adapter is None or not default_model_path().exists():
        pytest.skip("no shipped adapter or bundled model")
    scenes = sample_states(30, seed=HOLDOUT_SEED)
    res = agreement(scenes, list(SHIPPED_FLOOR), default_model_path(), adapter)
    for variant, floor in SHIPPED_FLOOR.items():
        r = res["styles"][variant]
        assert r["agreement"] >= floor, (variant, r["agreement"])
        assert r["unavailable_answers"] == 0 and r["teacher_actions_unused"] == []
    split = res["style_split"]
    assert split["states_where_teachers_disagree"] >= 5
    assert split["student_answers_differ"] >= STYLE_SPLIT_FLOOR, split
    assert split["student_answers_differ_where_teachers_agree"] <= 0.2, split


# the look-ahead adapter on the same 30 states, against the look-ahead teacher of each style:
# measured 0.90, 0.93, 0.97; the floors sit a little below
LOOKAHEAD_ADAPTER = Path(__file__).parents[1] / "models" / "adapters" / ADAPTER_FILE
LOOKAHEAD_FLOOR = {"adapter-lookahead-default": 0.8, "adapter-lookahead-conservative": 0.85,
                   "adapter-lookahead-aggressive": 0.85}


def test_lookahead_adapter_agrees_with_the_lookahead_teacher():
    if not LOOKAHEAD_ADAPTER.exists() or not default_model_path().exists():
        pytest.skip("no look-ahead adapter or bundled model")
    # the default: a bundled-model backend with no adapter named loads it
    assert LlamaBackend(default_model_path(), merged=False).adapter_path == LOOKAHEAD_ADAPTER
    variants = list(LOOKAHEAD_FLOOR)
    res = agreement(sample_states(30, seed=HOLDOUT_SEED), variants, default_model_path(),
                   LOOKAHEAD_ADAPTER, teachers=make_teachers(variants, "lookahead"))
    for variant, floor in LOOKAHEAD_FLOOR.items():
        r = res["styles"][variant]
        assert r["agreement"] >= floor, (variant, r["agreement"])
        assert r["unavailable_answers"] == 0 and r["teacher_actions_unused"] == []


def test_a_model_teacher_labels_the_examples_with_its_own_answers(tmp_path):
    model = default_model_path()
    if not model.exists():
        pytest.skip("bundled model not fetched")
    scenes = collect_states(4, seed=5)
    variants = ["adapter-conservative", "adapter-aggressive"]
    teachers = make_teachers(variants, "llama", "student", {"model": str(model), "adapter": "none"})
    plain = LlamaBackend(model, adapter="none")
    asked: dict[str, str] = {}

    class Recorded:  # the real teacher, with each answer written down
        def __init__(self, inner):
            self.inner = inner

        def decide(self, request):
            d = self.inner.decide(request)
            asked[plain.format_chat(request.messages) + prefill_for(request.allowed)] = d.best
            return d

    examples = build_examples(scenes, variants, plain.format_chat, seed=5,
                              teachers={v: Recorded(t) for v, t in teachers.items()})
    assert examples and len(asked) >= len(examples)
    assert all(asked[ex.context] == ex.action for ex in examples)
    # with prompt="student" the model reads the student's own request, as it was rendered
    seen = _record_requests(teachers[variants[0]], tmp_path / "fresh.sqlite")
    first = PromptTemplate.load(variants[0]).render(scenes[0], "IDLE")
    teachers[variants[0]].decide(first)
    assert [r.messages for r in seen] == [first.messages]


def _record_requests(teacher, cache: Path) -> list:
    """The requests that reach the teacher's model, in order; its decision cache is a new,
    empty one at ``cache``, so that every request does."""
    from offline_llmrl.cache import CachedBackend, DecisionCache

    cached = teacher if isinstance(teacher, CachedBackend) else teacher.backend
    assert isinstance(cached, CachedBackend)
    cached.cache = DecisionCache(cache)
    seen, model = [], cached.backend

    class Recording:
        name, model_id = model.name, model.model_id

        def decide(self, request):
            seen.append(request)
            return model.decide(request)

    cached.backend = Recording()
    return seen


def test_a_model_teacher_reads_the_paper_prompt_of_its_style(tmp_path):
    model = default_model_path()
    if not model.exists():
        pytest.skip("bundled model not fetched")
    scene = collect_states(2, seed=6)[1]
    teachers = make_teachers(["adapter-conservative"], "llama", None,
                             {"model": str(model), "adapter": "none"})
    teacher = teachers["adapter-conservative"]
    assert teacher.model_id.endswith("@conservative")
    seen = _record_requests(teacher, tmp_path / "fresh.sqlite")
    student_request = PromptTemplate.load("adapter-conservative").render(scene, "SLOWER")
    paper_request = PromptTemplate.load("conservative").render(scene, "SLOWER")
    assert student_request.messages != paper_request.messages
    teacher.decide(student_request)
    # the model read the paper prompt of the style, on the student's scene and last action
    assert [(r.messages, r.mode, r.variant) for r in seen] == [
        (paper_request.messages, "one", "conservative")]


def test_unknown_teacher_names_the_choices():
    with pytest.raises(FinetuneError, match="rules, lookahead, llama, openai, transformers"):
        make_teachers(["adapter-default"], "gpt-9")
    with pytest.raises(FinetuneError, match="adapter, paper"):
        make_teachers(["adapter-default"], "llama", "long")


# the shipped judge adapter on tests/data/judge_heldout.json: 32 episodes of drivers and trained
# agents outside its training data (scripts/judge_heldout.py --fixture over both held-out files
# of results/reported/proxy/), 8 the rules judge says Yes to and 8 it says No to per objective
# (some serve both), five of them conservative near misses whose only fault is a mean speed under
# the minimum. Measured: agreement 1.00 on both; the floors sit below
JUDGE_HELDOUT = Path(__file__).parent / "data" / "judge_heldout.json"
JUDGE_FLOOR = {"conservative": 0.9, "aggressive": 0.9}
JUDGE_ANSWER_FLOOR = 0.25  # each verdict's share of the bundled judge's answers


def test_shipped_judge_agrees_with_the_rules_judge_on_held_out_episodes():
    from offline_llmrl.finetune.judge import evaluate_judge, load_episodes
    from offline_llmrl.models import default_judge_adapter_path
    from offline_llmrl.rewards.judges import RulesJudge, make_judge
    from offline_llmrl.rewards.objectives import Objective

    if default_judge_adapter_path() is None or not default_model_path().exists():
        pytest.skip("no shipped judge adapter or bundled model")
    data = load_episodes(JUDGE_HELDOUT)
    judges, verdicts = {}, {}

    class Recorded:
        """The judge, each verdict kept by its episode (the checks below reuse them)."""

        def __init__(self, name: str, judge):
            self.name, self.inner, self.objective = name, judge, judge.objective

        def judge(self, episode, messages):
            v = self.inner.judge(episode, messages)
            verdicts[self.name, id(episode)] = v
            return v

    def bundled(obj: Objective):
        # the judge a proxy run gets: the bundled model, its judge adapter, no cache
        name = obj.name.removeprefix("adapter-")
        judges[name] = make_judge("llama", Objective.load(name), cache=False)
        assert judges[name].objective.name == obj.name
        return Recorded(name, judges[name])

    res = evaluate_judge(data, bundled)
    for name, floor in JUDGE_FLOOR.items():
        r = res[name]
        bal = r["balanced"]  # as many teacher Yes as No
        assert bal["episodes"] >= 16, r
        assert r["agreement"] >= floor and bal["agreement"] >= floor, (name, r)
        assert JUDGE_ANSWER_FLOOR <= bal["judge_yes_share"] <= 1 - JUDGE_ANSWER_FLOOR, (name, r)
        assert r["invalid"] == 0
    # the fault the first adapter missed: fine but for a mean speed just under 46 mph
    rule = Objective.load("conservative").rule
    slow = [d.episode for d in data if [k for k, _ in RulesJudge(rule).broken(d.episode)] ==
            ["speed"]]
    assert len(slow) >= 3
    assert all(("conservative", id(ep)) in verdicts for ep in slow)  # each judged above
    assert not any(verdicts["conservative", id(ep)].yes for ep in slow)
    for j in judges.values():
        j.close()


def test_judge_examples_come_from_recorded_drivers_and_the_rules_verdicts():
    from offline_llmrl.finetune.judge import (
        TRAIN_DRIVERS,
        judge_examples,
        label_episodes,
        make_driver,
        record_episodes,
    )
    from offline_llmrl.rewards.judges import RulesJudge
    from offline_llmrl.rewards.objectives import Objective

    recorded = record_episodes(8, seed=3, drivers=TRAIN_DRIVERS[:8])
    assert [d for d, _, _ in recorded] == list(TRAIN_DRIVERS[:8])
    data = label_episodes(recorded)
    for d in data:
        for name, yes in d.verdicts.items():
            obj = Objective.load(name)
            assert yes == RulesJudge(obj.rule).judge(d.episode).yes
    renderer = LlamaBackend(default_model_path(), adapter="none")
    examples = judge_examples(data, renderer.format_chat, balance=1.0)
    for ex in examples:
        assert ex.answer in ("Yes", "No") and ex.variant.startswith("adapter-")
        assert ex.context.endswith("<|im_start|>assistant\n") and "Checks: " in ex.context
    for v in ("adapter-conservative", "adapter-aggressive"):
        mine = [ex.answer for ex in examples if ex.variant == v]
        if "Yes" in mine:  # capped at the rarer verdict's count (balance 1.0)
            assert mine.count("Yes") == mine.count("No")
    with pytest.raises(FinetuneError, match="unknown driver 'taxi'"):
        make_driver("taxi", None, None)
    with pytest.raises(FinetuneError, match="style must be one of"):
        make_driver("rules-sleepy", None, None)


def test_judge_examples_keep_the_rare_near_misses_when_the_commoner_verdict_is_capped(
        scene_factory):
    """Thirty crashes, three episodes whose only fault is a speed just under the minimum, six
    clean ones: capped to six No, the three near misses are all kept (a random six of the 33
    would keep all three about 2 % of the time)."""
    import dataclasses

    from offline_llmrl.finetune.judge import JudgedEpisode, judge_examples
    from offline_llmrl.rewards import episode as E

    def drive(speed: float, crash_at: int | None = None) -> E.Episode:
        scene = scene_factory(ego_lane=1, speed=speed, n_lanes=3)
        ep = E.Episode(dt=1.0, lanes_count=3, start_lane=1, start_speed=speed)
        for i in range(30 if crash_at is None else crash_at):
            after = scene if i + 1 != crash_at else dataclasses.replace(scene, crashed=True)
            ep.facts.append(E.StepFact.from_scenes(i, 1.0, "IDLE", scene, after))
        ep.truncated, ep.terminated = crash_at is None, crash_at is not None
        return ep

    def judged(ep: E.Episode, yes: bool) -> JudgedEpisode:
        return JudgedEpisode("test", 0, ep, {"conservative": yes})

    data = ([judged(drive(22.0 + 0.5 * i), True) for i in range(6)]
            + [judged(drive(25.0, crash_at=k), False) for k in range(1, 31)]
            + [judged(drive(v), False) for v in (20.0, 20.2, 20.4)])  # 44.7-45.6 mph, min 46

    def flat(messages: list[dict[str, str]]) -> str:
        return "\n".join(m["content"] for m in messages)

    examples = judge_examples(data, flat, seed=0, balance=1.0)
    no = [ex.context for ex in examples if ex.answer == "No"]
    assert len(no) == 6 and sum(ex.answer == "Yes" for ex in examples) == 6
    near = [c for c in no if "collision none (ok)" in c]
    assert len(near) == 3 and all("minimum 46 (under)" in c for c in near)


def test_a_fine_tune_goes_on_from_a_shipped_adapter(tmp_path):
    """``--init-adapter``: the LoRA starts from the shipped mix adapter's weights, read back in
    the Hugging Face row order (q and k un-permuted), so one step at a learning rate too small to
    move anything exports that adapter again, tensor for tensor; from scratch the same step
    exports another (PEFT starts every lora_b at zero)."""
    import json

    import gguf
    from conftest import cli

    shipped = default_adapter_path("highway-135m-mix.gguf")
    if shipped is None or not default_model_path().exists():
        pytest.skip("bundled model or mix adapter not fetched")

    def tensors(path):
        return {t.name: np.array(t.data, dtype=np.float32) for t in gguf.GGUFReader(str(path)).tensors}

    def tune(name, *more):
        out = tmp_path / name
        assert cli("finetune", "--teacher", "lookahead", "--styles", "lookahead-default",
                   "--envs", "highway-fast-v0,intersection-v0", "--states", "8", "--holdout",
                   "0.25", "--max-steps", "1", "--batch", "2", "--lr", "1e-12", "--verify", "0",
                   "--eval-states", "0", "--out", out, "--report", tmp_path / f"{name}.json",
                   *more) == 0
        return tensors(out.with_suffix(".gguf")), json.loads((tmp_path / f"{name}.json").read_text())

    want = tensors(shipped)
    got, report = tune("again", "--init-adapter", "highway-135m-mix.gguf")
    assert report["init_adapter"] == "highway-135m-mix.gguf"
    assert got.keys() == want.keys() and len(want) == 420
    assert max(float(np.abs(got[k] - want[k]).max()) for k in want) < 1e-3
    fresh, report = tune("fresh")
    assert "init_adapter" not in report
    assert all(float(np.abs(v).max()) < 1e-6 for k, v in fresh.items() if k.endswith(".lora_b"))
