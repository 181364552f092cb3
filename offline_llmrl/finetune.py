"""LoRA fine-tuning of the bundled model on the rules teacher, exported as a llama.cpp adapter.

Each example is rendered exactly as the llama backend renders it (chat template plus the
grammar's pre-filled JSON prefix), so the loss falls only on the tokens the backend generates:
the action name and the closing ``"}``.
"""

from __future__ import annotations

import json
import math
import random
import time
from collections import Counter
from contextlib import closing
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offline_llmrl.actions import ACTION_INDEX, ACTIONS
from offline_llmrl.backends.rules import STYLES, RulesBackend
from offline_llmrl.decision import read_grammar, split_grammar
from offline_llmrl.probe import sample_states, varied_episodes
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.scene import Scene

# The student prompt variants the adapter is trained on, with the style their variant.yml names;
# the style sentence is the only part of the prompt that differs, so the student has to read it.
STUDENT_VARIANTS: dict[str, str] = {
    "student-default": "default",
    "student-conservative": "conservative",
    "student-aggressive": "aggressive",
}
TARGET_MODULES = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
GGUF_NAMES = {"q_proj": "attn_q", "k_proj": "attn_k", "v_proj": "attn_v", "o_proj": "attn_output",
              "gate_proj": "ffn_gate", "up_proj": "ffn_up", "down_proj": "ffn_down"}
HOLDOUT_SEED = 7919  # fresh rollouts for the shipped adapter's check, disjoint from training seeds


class FinetuneError(RuntimeError):
    pass


def variant_for(style: str) -> str:
    """``conservative`` -> ``student-conservative``; a variant name passes through."""
    name = style if style.startswith("student-") else f"student-{style}"
    if name not in STUDENT_VARIANTS:
        raise FinetuneError(f"unknown style {style!r}; choose from "
                            f"{', '.join(s.removeprefix('student-') for s in STUDENT_VARIANTS)}")
    return name


def teacher_style(variant: str) -> str:
    """The rules style a prompt variant asks for (its ``variant.yml`` ``style:``, else its name)."""
    style = PromptTemplate.load(variant).style
    return style if style in STYLES else "default"


def rules_rollout_states(n: int, seed: int = 0, env_id: str = "highway-fast-v0",
                         max_steps: int = 30, epsilon: float = 0.2) -> list[Scene]:
    """Scenes along rollouts driven by the rules teacher itself (mostly), one per step.

    A rules policy keeps up with traffic, so blocked lanes and close leaders show up more often
    than under random actions; epsilon-random steps keep the states varied.
    """
    from offline_llmrl.backends.rules import rank

    rng = random.Random(seed)
    scenes: list[Scene] = []
    with closing(varied_episodes(rng, env_id)) as episodes:
        for env in episodes:
            if len(scenes) >= n:
                break
            headways = STYLES[rng.choice(("default", "conservative", "aggressive"))]
            for _ in range(max_steps):
                scene = Scene.from_env(env)
                scenes.append(scene)
                if len(scenes) >= n:
                    break
                action = (rng.randrange(5) if rng.random() < epsilon
                          else ACTION_INDEX[rank(scene, headways)[0]])
                _, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    break
    return scenes


def collect_states(n: int, seed: int = 0) -> list[Scene]:
    """Half random-rollout states (the probe's sampler), half rules-driven rollout states."""
    half = n // 2
    return sample_states(half, seed) + rules_rollout_states(n - half, seed + 1)


def split_states(scenes: list[Scene], holdout: float, seed: int = 0
                 ) -> tuple[list[Scene], list[Scene]]:
    """``(train, held_out)`` by state: every style's copy of a state falls on the same side."""
    idx = list(range(len(scenes)))
    random.Random(seed).shuffle(idx)
    k = int(round(holdout * len(scenes)))
    return [scenes[i] for i in idx[k:]], [scenes[i] for i in idx[:k]]


@dataclass
class Example:
    context: str  # chat prompt plus the pre-filled prefix, as the llama backend sends it
    answer: str  # what the backend generates: the action and the closing quote and brace
    variant: str
    action: str


def prefill_for(allowed: tuple[str, ...]) -> str:
    return split_grammar(read_grammar("one"), "grammars/decision_one.gbnf", allowed)[0]


TEACHERS = ("rules", "llama", "openai", "transformers")
TEACHER_PROMPTS = ("student", "paper")


class Reprompted:
    """A teacher that reads its own prompt variant of the student's scene and last action."""

    def __init__(self, backend: Any, template: PromptTemplate) -> None:
        self.backend, self.template = backend, template
        self.name = getattr(backend, "name", "teacher")
        self.model_id = f"{getattr(backend, 'model_id', self.name)}@{template.name}"

    def decide(self, request: Any) -> Any:
        return self.backend.decide(
            self.template.render(request.scene, request.last_action, request.mode))


def make_teachers(variants: list[str], teacher: str = "rules", prompt: str | None = None,
                  options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Each student variant's teacher.

    ``rules``: the rules backend of the variant's style, on the student prompt. Any other
    backend (one instance, its answers cached like a training run's) reads ``prompt``:
    ``paper`` (default), the paper-length variant of the same style (``default``,
    ``conservative``, ``aggressive``), which a capable model reads best; or ``student``, the
    student's own compact prompt.
    """
    if teacher not in TEACHERS:
        raise FinetuneError(f"unknown teacher {teacher!r}; choose from {', '.join(TEACHERS)}")
    if teacher == "rules":
        return {v: RulesBackend(style=teacher_style(v)) for v in variants}
    prompt = prompt or "paper"
    if prompt not in TEACHER_PROMPTS:
        raise FinetuneError(f"unknown teacher prompt {prompt!r}; choose from "
                            f"{', '.join(TEACHER_PROMPTS)}")
    from offline_llmrl.backends import make_backend
    from offline_llmrl.cache import CachedBackend, DecisionCache
    from offline_llmrl.paths import cache_path

    backend = CachedBackend(make_backend(teacher, **(options or {})), DecisionCache(cache_path()))
    if prompt == "student":
        return dict.fromkeys(variants, backend)
    return {v: Reprompted(backend, PromptTemplate.load(teacher_style(v))) for v in variants}


def build_examples(scenes: list[Scene], variants: list[str], format_chat: Any,
                   seed: int = 0, teachers: dict[str, Any] | None = None) -> list[Example]:
    """One example per state and variant, the teacher's best action as the target; answers the
    teacher marks invalid (a failed or unreadable call) are left out."""
    rng = random.Random(seed)
    templates = {v: PromptTemplate.load(v) for v in variants}
    teachers = teachers or make_teachers(variants)
    out, seen = [], set()
    for scene in scenes:
        # the last action varies as in a rollout; IDLE is the start-of-episode value
        last = rng.choice(ACTIONS + ("IDLE",))
        for v in variants:
            request = templates[v].render(scene, last)
            decision = teachers[v].decide(request)
            best = decision.best
            if not decision.valid or best not in request.allowed:
                continue
            context = format_chat(request.messages) + prefill_for(request.allowed)
            # the compact scene is coarse, so many states render alike; a repeat costs a step
            if (context, best) in seen:
                continue
            seen.add((context, best))
            out.append(Example(context=context, answer=best + '"}', variant=v, action=best))
    return out


def load_hf(model_path: Path) -> tuple[Any, Any]:
    """The GGUF base dequantized to fp32 by transformers, with its tokenizer."""
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from transformers import AutoModelForCausalLM, AutoTokenizer

    tok = AutoTokenizer.from_pretrained(str(model_path.parent), gguf_file=model_path.name)
    model = AutoModelForCausalLM.from_pretrained(str(model_path.parent), gguf_file=model_path.name)
    return model, tok


def encode(tok: Any, ex: Example) -> tuple[list[int], list[int]]:
    """Context and answer tokenized apart, as llama.cpp sees the prompt and then generates."""
    ctx = tok(ex.context, add_special_tokens=False)["input_ids"]
    ans = tok(ex.answer, add_special_tokens=False)["input_ids"]
    return ctx + ans, [-100] * len(ctx) + ans


@dataclass
class TrainSettings:
    rank: int = 8
    alpha: float = 16.0
    lr: float = 1e-3
    batch: int = 8
    epochs: float = 1.0
    max_steps: int | None = None
    seed: int = 0
    threads: int = 2
    bf16: bool = True  # autocast matmuls to bfloat16: several times faster where the CPU has AMX


@dataclass
class TrainResult:
    steps: int
    examples: int
    seconds: float
    seconds_per_step: float
    losses: list[float] = field(default_factory=list)


def train_lora(model: Any, tok: Any, examples: list[Example], s: TrainSettings,
               progress: bool = True) -> tuple[Any, TrainResult]:
    """LoRA on every attention and MLP projection; loss on the answer tokens only."""
    import torch
    from peft import LoraConfig, get_peft_model
    from tqdm import tqdm

    torch.manual_seed(s.seed)
    torch.set_num_threads(s.threads)
    config = LoraConfig(r=s.rank, lora_alpha=s.alpha, lora_dropout=0.0, bias="none",
                        target_modules=list(TARGET_MODULES), task_type="CAUSAL_LM")
    model = get_peft_model(model, config)
    model.train()
    encoded = [encode(tok, ex) for ex in examples]
    rng = random.Random(s.seed)
    order: list[int] = []
    for _ in range(max(1, math.ceil(s.epochs))):
        epoch = list(range(len(encoded)))
        rng.shuffle(epoch)
        order += epoch
    order = order[:max(1, int(round(s.epochs * len(encoded))))]
    steps = math.ceil(len(order) / s.batch)
    if s.max_steps is not None:
        steps = min(steps, s.max_steps)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=s.lr, weight_decay=0.0)
    warm = max(1, steps // 20)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda i: min((i + 1) / warm, max(0.05, (steps - i) / max(1, steps - warm))))
    pad = tok.pad_token_id if tok.pad_token_id is not None else 0
    result = TrainResult(steps=steps, examples=len(examples), seconds=0.0, seconds_per_step=0.0)
    t0 = time.perf_counter()
    bar = tqdm(range(steps), desc="lora", disable=not progress, dynamic_ncols=True)
    for step in bar:
        batch = [encoded[i] for i in order[step * s.batch:(step + 1) * s.batch]]
        width = max(len(ids) for ids, _ in batch)
        ids = torch.full((len(batch), width), pad, dtype=torch.long)
        labels = torch.full((len(batch), width), -100, dtype=torch.long)
        mask = torch.zeros((len(batch), width), dtype=torch.long)
        for j, (x, y) in enumerate(batch):
            ids[j, :len(x)] = torch.tensor(x)
            labels[j, :len(y)] = torch.tensor(y)
            mask[j, :len(x)] = 1
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=s.bf16):
            loss = answer_loss(model, ids, mask, labels)
        loss.backward()
        opt.step()
        sched.step()
        opt.zero_grad(set_to_none=True)
        result.losses.append(float(loss.detach()))
        recent = result.losses[-20:]
        bar.set_postfix(loss=f"{sum(recent) / len(recent):.4f}")
    result.seconds = time.perf_counter() - t0
    result.seconds_per_step = result.seconds / max(1, steps)
    model.eval()
    return model, result


def answer_loss(model: Any, ids: Any, mask: Any, labels: Any) -> Any:
    """Cross-entropy on the answer tokens, projecting only those positions onto the vocabulary."""
    import torch

    causal = model.get_base_model()
    hidden = causal.model(input_ids=ids, attention_mask=mask).last_hidden_state
    target = labels[:, 1:]
    keep = target != -100
    logits = causal.lm_head(hidden[:, :-1][keep])
    return torch.nn.functional.cross_entropy(logits.float(), target[keep])


def _permute(w: np.ndarray, n_head: int) -> np.ndarray:
    """llama.cpp's converter row order for q and k (rotary halves interleaved)."""
    return w.reshape(n_head, 2, w.shape[0] // n_head // 2, *w.shape[1:]).swapaxes(1, 2).reshape(w.shape)


def export_adapter(peft_model: Any, base_gguf: Path, out: Path, alpha: float,
                   dtype: str = "f16") -> Path:
    """Write the LoRA as a GGUF adapter that ``llama_cpp.Llama(lora_path=...)`` applies."""
    import gguf

    reader = gguf.GGUFReader(str(base_gguf))
    base_names = {t.name for t in reader.tensors}
    field_ = reader.fields

    def _int(key: str) -> int:
        f = field_[key]
        return int(f.parts[f.data[0]][0])

    n_head = _int("llama.attention.head_count")
    n_head_kv = _int("llama.attention.head_count_kv")
    np_dtype = np.float16 if dtype == "f16" else np.float32
    tensors: list[tuple[str, np.ndarray]] = []
    for name, module in peft_model.named_modules():
        if not hasattr(module, "lora_A") or "default" not in getattr(module, "lora_A", {}):
            continue
        parts = name.split(".")
        proj = parts[-1]
        layer = int(parts[parts.index("layers") + 1])
        a = module.lora_A["default"].weight.detach().float().numpy()
        b = module.lora_B["default"].weight.detach().float().numpy()
        if proj == "q_proj":
            b = _permute(b, n_head)
        elif proj == "k_proj":
            b = _permute(b, n_head_kv)
        base = f"blk.{layer}.{GGUF_NAMES[proj]}.weight"
        if base not in base_names:
            raise FinetuneError(f"{base} is not a tensor of {base_gguf.name}")
        tensors += [(base + ".lora_a", a.astype(np_dtype)), (base + ".lora_b", b.astype(np_dtype))]
    if not tensors:
        raise FinetuneError("the model has no LoRA layers to export")
    from offline_llmrl.merge import write_gguf

    part = out.with_suffix(".part")
    writer = gguf.GGUFWriter(str(part), "llama")
    writer.add_type(gguf.GGUFType.ADAPTER)
    writer.add_string(gguf.Keys.Adapter.TYPE, "lora")
    writer.add_float32(gguf.Keys.Adapter.LORA_ALPHA, float(alpha))
    for tname, arr in tensors:
        writer.add_tensor(tname, np.ascontiguousarray(arr))
    return write_gguf(writer, part, out)


def export_hf(peft_model: Any, tok: Any, out_dir: Path, dtype: str = "bfloat16") -> Path:
    """The LoRA folded into the fp32 base, saved as a Hugging Face folder (safetensors and
    tokenizer) that ``--backend transformers --model DIR`` loads. Folds the adapter in place:
    call it after everything that needs the PEFT model."""
    import torch

    out_dir = Path(out_dir)
    merged = peft_model.merge_and_unload()
    merged = merged.to(getattr(torch, dtype))
    # loaded from GGUF, the weights are already dequantized: drop the marker that blocks saving
    merged.hf_quantizer = None
    merged.is_quantized = False
    if hasattr(merged.config, "quantization_config"):
        del merged.config.quantization_config
    merged.save_pretrained(str(out_dir), safe_serialization=True)
    tok.save_pretrained(str(out_dir))
    return out_dir


def action_scores(peft_model: Any, tok: Any, ex: Example, allowed: tuple[str, ...]
                  ) -> dict[str, float]:
    """Log-probability the PEFT model gives each allowed answer after the context."""
    import torch

    scores = {}
    with torch.no_grad():
        for a in allowed:
            ids, labels = encode(tok, Example(ex.context, a + '"}', ex.variant, a))
            logits = peft_model(input_ids=torch.tensor([ids])).logits[0, :-1]
            logp = torch.log_softmax(logits.float(), -1)
            tgt = torch.tensor(labels[1:])
            keep = tgt != -100
            scores[a] = float(logp[keep].gather(1, tgt[keep][:, None]).sum())
    return scores


def last_logits_hf(model: Any, tok: Any, context: str) -> np.ndarray:
    import torch

    with torch.no_grad():
        ids = tok(context, add_special_tokens=False)["input_ids"]
        return model(input_ids=torch.tensor([ids])).logits[0, -1].float().numpy()


def last_logits_llama(backend: Any, context: str) -> np.ndarray:
    """Next-token logits of the llama backend after ``context``, from a fresh KV state."""
    llm = backend.llm
    tokens = llm.tokenize(context.encode(), add_bos=False, special=True)
    llm.reset()
    llm.eval(tokens)
    # without logits_all the Python-side score buffer is not filled; read the context's own
    return np.ctypeslib.as_array(llm._ctx.get_logits(), shape=(llm.n_vocab(),)).astype(np.float32)


def verify_export(peft_model: Any, tok: Any, adapter: Path, base_gguf: Path, scenes: list[Scene],
                  variants: list[str], threads: int = 2) -> dict[str, Any]:
    """The exported adapter under llama.cpp answers as the PEFT model does, and moves logits."""
    from offline_llmrl.backends.llama import LlamaBackend

    plain = LlamaBackend(base_gguf, n_threads=threads, adapter="none")
    tuned = LlamaBackend(base_gguf, n_threads=threads, adapter=adapter)
    same, n, hf_gap, base_gap = 0, 0, [], []
    for i, scene in enumerate(scenes):
        for v in variants:
            request = PromptTemplate.load(v).render(scene, ACTIONS[i % 5])
            ctx = tuned.format_chat(request.messages) + prefill_for(request.allowed)
            ex = Example(ctx, "", v, "")
            hf = action_scores(peft_model, tok, ex, request.allowed)
            got = tuned.decide(request).best
            same += got == max(hf, key=hf.get)
            n += 1
            lt, lp = last_logits_llama(tuned, ctx), last_logits_llama(plain, ctx)
            lh = last_logits_hf(peft_model, tok, ctx)
            hf_gap.append(float(np.abs(lt - lh).max()))
            base_gap.append(float(np.abs(lt - lp).max()))
    return {"prompts": n, "same_answer_as_peft": same / max(1, n),
            "max_abs_logit_diff_vs_peft": max(hf_gap), "max_abs_logit_diff_vs_base": max(base_gap)}


def evaluate(scenes: list[Scene], variants: list[str], model: Path, adapter: Path | str,
             threads: int = 2, teachers: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per-style agreement with its teacher, and whether the style text changes the answers."""
    from offline_llmrl.backends.llama import LlamaBackend
    from offline_llmrl.probe import probe

    backend = LlamaBackend(model, n_threads=threads, adapter=adapter)
    res: dict[str, Any] = {"backend": backend.model_id, "styles": {}}
    # each state's (student answer, teacher answer) per variant, from the probe itself
    pairs: dict[str, list[tuple[str, str]]] = {}
    teachers = teachers or make_teachers(variants)
    for v in variants:
        pairs[v] = []
        r = probe(backend, scenes, PromptTemplate.load(v), teacher=teachers[v], record=pairs[v])
        res["styles"][v] = {k: r[k] for k in ("agreement", "action_share", "entropy_bits",
                                              "unavailable_answers", "latency_p50_s",
                                              "latency_p95_s", "teacher", "confusion")}
        used = {a for a, row in r["confusion"].items() if sum(row.values())}
        res["styles"][v]["teacher_actions_unused"] = sorted(a for a in used
                                                            if not r["action_share"][a])
    cons, aggr = "student-conservative", "student-aggressive"
    if cons in variants and aggr in variants:
        split = [i for i, (c, a) in enumerate(zip(pairs[cons], pairs[aggr], strict=True))
                 if c[1] != a[1]]
        differ = sum(pairs[cons][i][0] != pairs[aggr][i][0] for i in split)
        both = sum(pairs[cons][i][0] == pairs[cons][i][1] and pairs[aggr][i][0] == pairs[aggr][i][1]
                   for i in split)
        same = sorted(set(range(len(scenes))) - set(split))
        res["style_split"] = {
            "states_where_teachers_disagree": len(split),
            "student_answers_differ": differ / max(1, len(split)),
            "student_matches_both_teachers": both / max(1, len(split)),
            "student_answers_differ_where_teachers_agree":
                sum(pairs[cons][i][0] != pairs[aggr][i][0] for i in same) / max(1, len(same)),
        }
    return res


def finetune(styles: list[str], states: int, out: Path, model: Path, seed: int = 0,
             holdout: float = 0.1, settings: TrainSettings | None = None, verify: int = 4,
             eval_states: int | None = None, progress: bool = True, report_path: Path | None = None,
             log: Any = print, teacher: str = "rules", teacher_prompt: str | None = None,
             teacher_options: dict[str, Any] | None = None,
             hf_out: Path | None = None) -> dict[str, Any]:
    """Sample, render, label by ``teacher``, train, export to ``out`` (``.gguf`` added) and
    measure against the same teacher; returns a report."""
    from offline_llmrl.backends.llama import LlamaBackend

    settings = settings or TrainSettings(seed=seed)
    variants = [variant_for(s) for s in styles]
    teachers = make_teachers(variants, teacher, teacher_prompt, teacher_options)
    out = Path(out)
    gguf_out = out if out.suffix == ".gguf" else out.with_name(out.name + ".gguf")
    t0 = time.perf_counter()
    scenes = collect_states(states, seed)
    train_scenes, held = split_states(scenes, holdout, seed)
    log(f"states: {len(train_scenes)} train, {len(held)} held out ({time.perf_counter() - t0:.0f} s)")
    renderer = LlamaBackend(model, n_threads=settings.threads, adapter="none")
    examples = build_examples(train_scenes, variants, renderer.format_chat, seed, teachers)
    if not examples:
        raise FinetuneError(f"the {teacher} teacher gave no valid answer; check its backend")
    del renderer
    targets = Counter((ex.variant, ex.action) for ex in examples)
    hf_model, tok = load_hf(model)
    peft_model, result = train_lora(hf_model, tok, examples, settings, progress)
    log(f"trained {result.steps} steps in {result.seconds:.0f} s "
        f"({result.seconds_per_step:.2f} s/step)")
    export_adapter(peft_model, model, gguf_out, settings.alpha)
    report: dict[str, Any] = {
        "teacher": {v: t.model_id for v, t in teachers.items()},
        "styles": {v: teacher_style(v) for v in variants},
        "states": states, "train_states": len(train_scenes), "held_out_states": len(held),
        "examples": len(examples), "targets": {f"{v}:{a}": c for (v, a), c in sorted(targets.items())},
        "settings": asdict(settings), "train": {k: v for k, v in asdict(result).items()
                                                 if k != "losses"},
        "final_loss": sum(result.losses[-20:]) / max(1, len(result.losses[-20:])),
        "adapter": str(gguf_out), "adapter_bytes": gguf_out.stat().st_size,
    }
    if verify:
        report["verify"] = verify_export(peft_model, tok, gguf_out, model, held[:verify], variants,
                                         settings.threads)
        log(f"verify: {report['verify']}")
    if eval_states != 0 and held:
        probe_scenes = held[:eval_states] if eval_states else held
        report["eval"] = evaluate(probe_scenes, variants, model, gguf_out, settings.threads,
                                  teachers)
        report["eval_base"] = evaluate(probe_scenes, variants, model, "none", settings.threads,
                                       teachers)
    if hf_out:
        report["hf_folder"] = str(export_hf(peft_model, tok, Path(hf_out)))
        log(f"merged Hugging Face folder: {report['hf_folder']}")
    if report_path:
        Path(report_path).parent.mkdir(parents=True, exist_ok=True)
        Path(report_path).write_text(json.dumps(report, indent=1))
    return report
