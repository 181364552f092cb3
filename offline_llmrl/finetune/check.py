"""Checks of a trained adapter: llama.cpp applies the export as PEFT does, and on held-out states
the student agrees with its teachers and reads the style sentence."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from offline_llmrl.actions import ACTIONS
from offline_llmrl.finetune.data import Example, make_teachers, prefill_for
from offline_llmrl.finetune.lora import encode
from offline_llmrl.probe import probe
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.scene import Scene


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
    """Next-token logits of the llama backend after ``context``. The tokens its KV cache already
    holds from the last call or decision (the shared system prompt, the same request) are kept,
    as llama.cpp's own generate keeps them, and only the rest is evaluated: at least the last
    two tokens, since a batch of one token takes another kernel whose logits differ from a fresh
    evaluation's by up to 0.5 (measured), where two or more give them bit for bit."""
    llm = backend.llm
    tokens = llm.tokenize(context.encode(), add_bos=False, special=True)
    held = llm.input_ids[:llm.n_tokens]
    keep = 0
    for a, b in zip(held, tokens[:-2], strict=False):
        if a != b:
            break
        keep += 1
    llm.n_tokens = keep  # eval() drops the KV cache from here on
    llm.eval(tokens[keep:])
    # without logits_all the Python-side score buffer is not filled; read the context's own
    return np.ctypeslib.as_array(llm._ctx.get_logits(), shape=(llm.n_vocab(),)).astype(np.float32)


def verify_export(peft_model: Any, tok: Any, adapter: Path, base_gguf: Path, scenes: list[Scene],
                  variants: list[str], threads: int | None = None,
                  actions: list[tuple[str, ...]] | None = None) -> dict[str, Any]:
    """The exported adapter under llama.cpp answers as the PEFT model does, and moves logits.
    ``actions``: each scene's env's own actions, which the previous action is taken from."""
    from offline_llmrl.backends.llama import LlamaBackend

    plain = LlamaBackend(base_gguf, n_threads=threads, adapter="none")
    tuned = LlamaBackend(base_gguf, n_threads=threads, adapter=adapter)
    same, n, hf_gap, base_gap = 0, 0, [], []
    for i, scene in enumerate(scenes):
        for v in variants:
            own = actions[i] if actions else ACTIONS
            request = PromptTemplate.load(v).render(scene, own[i % len(own)])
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


def agreement(scenes: list[Scene], variants: list[str], model: Path, adapter: Path | str,
              threads: int | None = None, teachers: dict[str, Any] | None = None,
              groups: list[str] | None = None) -> dict[str, Any]:
    """Per-style agreement with its teacher, and whether the style text changes the answers.
    ``groups``: a tag per scene (its env); ``by_group`` then holds each tag's agreement per
    style, counted from the same answers."""
    from offline_llmrl.backends.llama import LlamaBackend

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
    if groups is not None:
        if len(groups) != len(scenes):
            raise ValueError(f"{len(groups)} groups for {len(scenes)} scenes")
        res["by_group"] = {}
        for g in dict.fromkeys(groups):
            idx = [i for i, t in enumerate(groups) if t == g]
            res["by_group"][g] = {"states": len(idx), "styles": {
                v: {"agreement": sum(pairs[v][i][0] == pairs[v][i][1] for i in idx) / len(idx)}
                for v in variants}}
    cons, aggr = "adapter-conservative", "adapter-aggressive"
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
