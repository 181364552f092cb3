"""A LoRA adapter folded into its base GGUF, so llama.cpp runs one matmul per projection.

llama.cpp applies a ``lora_path`` adapter at run time as two extra small matmuls beside every
adapted projection (420 for the shipped adapter), which costs about as much as the projections
themselves on a 135M model. Merging computes ``W + (alpha / r) * B @ A`` once, on the
dequantized base weights, and writes the result as Q8_0 (the Q4_1 grid of the base is too
coarse to keep a low-rank update); every other tensor and all metadata are copied unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offline_llmrl.models import ModelError, check_gguf, models_dir, sha256_file

MERGED_KEY = "offline_llmrl.merged_adapter_sha256"
QTYPES = ("Q8_0", "F16", "F32")


def merged_path(base: Path, adapter: Path, folder: Path | None = None) -> Path:
    """Where ``models merge`` puts ``base`` + ``adapter``; the adapter's hash is in the name."""
    stem = Path(base).name.split(".")[0]
    return Path(folder or models_dir()) / (
        f"{stem}+{Path(adapter).stem}-{sha256_file(Path(adapter))[:8]}.merged.gguf")


def find_merged(base: Path, adapter: Path) -> Path | None:
    """A merged file built from exactly this adapter, next to the base or in ``models/``."""
    for folder in dict.fromkeys((Path(base).parent, models_dir())):
        path = merged_path(base, adapter, folder)
        if path.exists():
            return path
    return None


def _field(reader, key: str):  # noqa: ANN001, ANN202
    f = reader.fields[key]
    return f.contents()


def merge_lora(base: Path, adapter: Path, out: Path | None = None, qtype: str = "Q8_0",
               scale: float = 1.0) -> Path:
    """Write ``base`` with ``adapter`` folded in; returns the path (default: ``merged_path``)."""
    import gguf

    base, adapter = Path(base), Path(adapter)
    check_gguf(base)
    check_gguf(adapter)
    if qtype not in QTYPES:
        raise ModelError(f"--qtype must be one of {', '.join(QTYPES)}, got {qtype!r}")
    out = Path(out) if out else merged_path(base, adapter, base.parent)
    lora = gguf.GGUFReader(str(adapter))
    if "adapter.type" not in lora.fields or _field(lora, "adapter.type") != "lora":
        raise ModelError(f"{adapter} is not a LoRA adapter GGUF (no adapter.type = lora)")
    alpha = float(_field(lora, "adapter.lora.alpha"))
    pairs: dict[str, dict[str, np.ndarray]] = {}
    for t in lora.tensors:
        name, _, part = t.name.rpartition(".")
        pairs.setdefault(name, {})[part] = np.asarray(t.data, dtype=np.float32)
    reader = gguf.GGUFReader(str(base))
    arch = _field(reader, "general.architecture")
    part = out.with_name(out.name + ".part")
    writer = gguf.GGUFWriter(str(part), arch)
    for key, f in reader.fields.items():
        if key.startswith("GGUF.") or key in ("general.architecture", "general.file_type"):
            continue
        vtype = f.types[0]
        sub = f.types[-1] if vtype == gguf.GGUFValueType.ARRAY else None
        writer.add_key_value(key, f.contents(), vtype, sub_type=sub)
    writer.add_file_type({"Q8_0": gguf.LlamaFileType.MOSTLY_Q8_0, "F16": gguf.LlamaFileType.MOSTLY_F16,
                          "F32": gguf.LlamaFileType.ALL_F32}[qtype])
    writer.add_string(MERGED_KEY, sha256_file(adapter))
    target = getattr(gguf.GGMLQuantizationType, qtype)
    done = set()
    for t in reader.tensors:
        if t.name not in pairs:
            writer.add_tensor(t.name, np.asarray(t.data), raw_dtype=t.tensor_type)
            continue
        ab = pairs[t.name]
        a, b = ab["lora_a"], ab["lora_b"]  # (r, in), (out, r)
        w = gguf.quants.dequantize(np.asarray(t.data), t.tensor_type).astype(np.float32)
        if w.shape != (b.shape[0], a.shape[1]):
            raise ModelError(f"{adapter}: {t.name} update is {b.shape[0]}x{a.shape[1]}, "
                             f"the base tensor {w.shape[0]}x{w.shape[1]}")
        w += (scale * alpha / a.shape[0]) * (b @ a)
        if qtype == "F32":
            writer.add_tensor(t.name, w)
        elif qtype == "F16":
            writer.add_tensor(t.name, w.astype(np.float16))
        else:
            writer.add_tensor(t.name, gguf.quants.quantize(w, target), raw_dtype=target)
        done.add(t.name)
    missing = sorted(set(pairs) - done)
    if missing:
        part.unlink(missing_ok=True)
        raise ModelError(f"{adapter} adapts {missing[0]}, which {base.name} does not have")
    return write_gguf(writer, part, out)


def write_gguf(writer, part: Path, out: Path) -> Path:  # noqa: ANN001
    """Write what ``writer`` (a ``gguf.GGUFWriter`` opened on ``part``) holds, then move it to
    ``out``: a reader never sees a half-written file."""
    out.parent.mkdir(parents=True, exist_ok=True)
    writer.write_header_to_file()
    writer.write_kv_data_to_file()
    writer.write_tensors_to_file()
    writer.close()
    part.replace(out)
    return out
