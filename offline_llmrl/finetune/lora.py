"""LoRA training of the Hugging Face copy of the bundled GGUF, with the loss on the answer only."""

from __future__ import annotations

import math
import os
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offline_llmrl.finetune.data import Example, FinetuneError

# every attention and MLP projection; export.GGUF_NAMES maps each to its llama.cpp tensor
TARGET_MODULES = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")


def load_hf(model_path: Path) -> tuple[Any, Any]:
    """The GGUF base dequantized to fp32 by transformers, with its tokenizer (from the folder
    ``models.dequantized_folder`` keeps, so only the first load de-quantises)."""
    import os

    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from transformers import AutoModelForCausalLM, AutoTokenizer

    from offline_llmrl.models import dequantized_folder

    folder = str(dequantized_folder(model_path))
    tok = AutoTokenizer.from_pretrained(folder, local_files_only=True)
    model = AutoModelForCausalLM.from_pretrained(folder, local_files_only=True)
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
    # torch's threads, and llama.cpp's where the pipeline renders and checks: None is
    # OFFLINE_LLMRL_THREADS, else up to 2 (backends.llama.default_threads)
    threads: int | None = None
    # autocast matmuls to bfloat16: several times faster where the CPU has AMX or AVX512-BF16,
    # and many times slower where it has neither (torch falls back to a scalar kernel on one
    # thread: minutes a step on an AVX2-only CPU). None: on where the CPU has them.
    bf16: bool | None = None

    def __post_init__(self) -> None:
        if self.bf16 is None:
            self.bf16 = cpu_has_bf16()
        if self.threads is None:
            from offline_llmrl.backends.llama import default_threads

            self.threads = default_threads()


def cpu_has_bf16(cpuinfo: str = "/proc/cpuinfo") -> bool:
    """Whether the CPU multiplies bfloat16 in hardware (AMX or AVX512-BF16), from its flags."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return False
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines()
                  if line.startswith("flags")), [])
    return "amx_bf16" in flags or "avx512_bf16" in flags


@dataclass
class TrainResult:
    steps: int
    examples: int
    seconds: float
    seconds_per_step: float
    losses: list[float] = field(default_factory=list)
    resumed_from: int = 0  # the step a checkpoint gave back (0: trained from the start)


CHECKPOINT_FILE = "lora-state.pt"


def load_checkpoint(folder: Path | None, steps: int, examples: int) -> dict[str, Any] | None:
    """The state ``save_checkpoint`` left in ``folder`` for this run, or None where there is
    none; a state of a run with another length or other examples is refused, not mixed in."""
    if folder is None or not (Path(folder) / CHECKPOINT_FILE).exists():
        return None
    import torch

    state = torch.load(Path(folder) / CHECKPOINT_FILE, weights_only=False)
    if (state["steps"], state["examples"]) != (steps, examples):
        raise FinetuneError(
            f"{folder}: its checkpoint is of a run of {state['steps']} steps over "
            f"{state['examples']} examples, not {steps} over {examples}; "
            f"pass another --work-dir or remove that one")
    return state


def save_checkpoint(folder: Path, state: dict[str, Any]) -> None:
    """Written whole or not at all: a run stopped while saving keeps the previous state."""
    import torch

    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / (CHECKPOINT_FILE + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, folder / CHECKPOINT_FILE)


def train_lora(model: Any, tok: Any, examples: list[Example], s: TrainSettings,
               progress: bool = True, checkpoint: Path | None = None,
               save_every: int = 10,
               start: Callable[[Any], Any] | None = None) -> tuple[Any, TrainResult]:
    """LoRA on every attention and MLP projection; loss on the answer tokens only.

    ``checkpoint``: a folder where the LoRA weights, the optimizer and the schedule are saved
    every ``save_every`` steps and at the end; a run given a folder that holds a state of the
    same run goes on from its step, and ends with the weights an unbroken run ends with.
    ``start``: called with the fresh PEFT model to set its LoRA weights before training (an
    earlier adapter to go on from, ``export.import_adapter``); a checkpoint's state replaces
    them."""
    import torch
    from peft import LoraConfig, get_peft_model, get_peft_model_state_dict, set_peft_model_state_dict
    from tqdm import tqdm

    torch.manual_seed(s.seed)
    torch.set_num_threads(s.threads)
    config = LoraConfig(r=s.rank, lora_alpha=s.alpha, lora_dropout=0.0, bias="none",
                        target_modules=list(TARGET_MODULES), task_type="CAUSAL_LM")
    model = get_peft_model(model, config)
    if start is not None:
        start(model)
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
    earlier = 0.0  # seconds a resumed run had trained before
    state = load_checkpoint(checkpoint, steps, len(examples))
    if state is not None:
        set_peft_model_state_dict(model, state["lora"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["schedule"])
        result.resumed_from, result.losses, earlier = state["step"], state["losses"], state["seconds"]
    t0 = time.perf_counter()
    bar = tqdm(range(result.resumed_from, steps), desc="lora", disable=not progress,
               dynamic_ncols=True, initial=result.resumed_from, total=steps)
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
        if checkpoint is not None and ((step + 1) % max(1, save_every) == 0 or step + 1 == steps):
            save_checkpoint(Path(checkpoint), {
                "steps": steps, "examples": len(examples), "step": step + 1,
                "losses": result.losses, "seconds": earlier + time.perf_counter() - t0,
                "lora": get_peft_model_state_dict(model), "optimizer": opt.state_dict(),
                "schedule": sched.state_dict()})
    result.seconds = earlier + time.perf_counter() - t0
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
