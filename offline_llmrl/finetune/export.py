"""The trained LoRA written out: a GGUF adapter for llama.cpp, or a merged Hugging Face folder."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from offline_llmrl.finetune.data import FinetuneError
from offline_llmrl.merge import write_gguf
from offline_llmrl.models import drop_gguf_quantizer

# llama.cpp tensor names of the projections lora.TARGET_MODULES trains
GGUF_NAMES = {"q_proj": "attn_q", "k_proj": "attn_k", "v_proj": "attn_v", "o_proj": "attn_output",
              "gate_proj": "ffn_gate", "up_proj": "ffn_up", "down_proj": "ffn_down"}


def _permute(w: np.ndarray, n_head: int) -> np.ndarray:
    """llama.cpp's converter row order for q and k (rotary halves interleaved)."""
    return w.reshape(n_head, 2, w.shape[0] // n_head // 2, *w.shape[1:]).swapaxes(1, 2).reshape(w.shape)


def _unpermute(w: np.ndarray, n_head: int) -> np.ndarray:
    """``_permute`` undone: the Hugging Face row order of a q or k projection."""
    return w.reshape(n_head, w.shape[0] // n_head // 2, 2, *w.shape[1:]).swapaxes(1, 2).reshape(w.shape)


def _head_counts(reader: Any) -> tuple[int, int]:
    fields = reader.fields

    def _int(key: str) -> int:
        f = fields[key]
        return int(f.parts[f.data[0]][0])

    return _int("llama.attention.head_count"), _int("llama.attention.head_count_kv")


def _lora_layers(peft_model: Any) -> Iterator[tuple[str, str, Any]]:
    """``(projection, llama.cpp tensor name, module)`` of every LoRA layer of ``peft_model``."""
    for name, module in peft_model.named_modules():
        if not hasattr(module, "lora_A") or "default" not in getattr(module, "lora_A", {}):
            continue
        parts = name.split(".")
        proj = parts[-1]
        yield proj, f"blk.{int(parts[parts.index('layers') + 1])}.{GGUF_NAMES[proj]}.weight", module


def check_adapter(adapter_gguf: Path, rank: int, alpha: float) -> Any:
    """The GGUF reader of a LoRA adapter whose rank and alpha (from its header) are ``rank``
    and ``alpha``; else one line naming the option that matches it. An adapter that names no
    alpha is taken at ``alpha``."""
    import gguf

    try:
        reader = gguf.GGUFReader(str(adapter_gguf))
    except (OSError, ValueError) as exc:
        raise FinetuneError(f"{adapter_gguf}: not a readable GGUF adapter ({exc})") from None
    lora_a = next((t for t in reader.tensors if t.name.endswith(".lora_a")), None)
    if lora_a is None:
        raise FinetuneError(f"{adapter_gguf.name} holds no LoRA tensors; pass a LoRA GGUF adapter")
    saved_rank = int(np.array(lora_a.data).shape[0])
    if saved_rank != rank:
        raise FinetuneError(f"--init-adapter: {adapter_gguf.name} is LoRA rank {saved_rank}; "
                            f"pass --rank {saved_rank}")
    field = reader.fields.get(gguf.Keys.Adapter.LORA_ALPHA)
    if field is not None:
        saved_alpha = float(field.parts[field.data[0]][0])
        if abs(saved_alpha - alpha) > 1e-6:
            raise FinetuneError(f"--init-adapter: {adapter_gguf.name} was trained with LoRA "
                                f"alpha {saved_alpha:g}; pass --alpha {saved_alpha:g}")
    return reader


def import_adapter(peft_model: Any, adapter_gguf: Path, base_gguf: Path, rank: int,
                   alpha: float) -> int:
    """Load a GGUF LoRA adapter (as ``export_adapter`` writes it) into ``peft_model``'s LoRA
    layers, so training goes on from it; returns the layers loaded. Refused, in one line, where
    the adapter's rank, alpha or projections differ from the model's."""
    import gguf
    import torch

    reader = check_adapter(adapter_gguf, rank, alpha)
    n_head, n_head_kv = _head_counts(gguf.GGUFReader(str(base_gguf)))
    # the reader's array is the GGUF's (reversed) shape in numpy order: rows, columns
    saved = {t.name: np.array(t.data, dtype=np.float32) for t in reader.tensors}
    loaded = 0
    for proj, base, module in _lora_layers(peft_model):
        try:
            a, b = saved.pop(base + ".lora_a"), saved.pop(base + ".lora_b")
        except KeyError:
            raise FinetuneError(f"{adapter_gguf.name} has no LoRA for {base}; it was not "
                                f"trained on this model's projections") from None
        if proj == "q_proj":
            b = _unpermute(b, n_head)
        elif proj == "k_proj":
            b = _unpermute(b, n_head_kv)
        wa, wb = module.lora_A["default"].weight, module.lora_B["default"].weight
        if a.shape != tuple(wa.shape) or b.shape != tuple(wb.shape):
            raise FinetuneError(f"{adapter_gguf.name}: {base} is shaped {a.shape} / {b.shape}, "
                                f"the model's LoRA {tuple(wa.shape)} / {tuple(wb.shape)}; it was "
                                f"trained on another base model")
        with torch.no_grad():
            wa.copy_(torch.from_numpy(a))
            wb.copy_(torch.from_numpy(b))
        loaded += 1
    if saved:
        raise FinetuneError(f"{adapter_gguf.name} has LoRA tensors this model has no layer for "
                            f"({sorted(saved)[0]})")
    return loaded


def export_adapter(peft_model: Any, base_gguf: Path, out: Path, alpha: float,
                   dtype: str = "f16") -> Path:
    """Write the LoRA as a GGUF adapter that ``llama_cpp.Llama(lora_path=...)`` applies."""
    import gguf

    reader = gguf.GGUFReader(str(base_gguf))
    base_names = {t.name for t in reader.tensors}
    n_head, n_head_kv = _head_counts(reader)
    np_dtype = np.float16 if dtype == "f16" else np.float32
    tensors: list[tuple[str, np.ndarray]] = []
    for proj, base, module in _lora_layers(peft_model):
        a = module.lora_A["default"].weight.detach().float().numpy()
        b = module.lora_B["default"].weight.detach().float().numpy()
        if proj == "q_proj":
            b = _permute(b, n_head)
        elif proj == "k_proj":
            b = _permute(b, n_head_kv)
        if base not in base_names:
            raise FinetuneError(f"{base} is not a tensor of {base_gguf.name}")
        tensors += [(base + ".lora_a", a.astype(np_dtype)), (base + ".lora_b", b.astype(np_dtype))]
    if not tensors:
        raise FinetuneError("the model has no LoRA layers to export")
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
    drop_gguf_quantizer(merged)  # loaded from a GGUF: the marker that blocks saving
    merged.save_pretrained(str(out_dir), safe_serialization=True)
    tok.save_pretrained(str(out_dir))
    return out_dir
