"""The GGUF de-quantised into a local HF folder (``models.dequantized_folder``, what the
transformers backend and the LoRA fine-tuning load), side by side in one process: transformers'
GGUF loading as it is, against the same loading with each file parsed once and gguf's
tensor-name map built once (``models.gguf_parsed_once``, used by ``dequantized_folder``).

    python scripts/bench_dequantize.py [--gguf FILE] [--json]

Each side converts the bundled model (or ``--gguf``) into a scratch folder of its own; the
saved weights and tokenizer files are checked identical. The figure is each side's wall time
(the tokenizer, the model and the save) and their ratio.
"""

from __future__ import annotations

import argparse
import contextlib
import filecmp
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl import models  # noqa: E402


def convert(gguf: Path, dest: Path, once: bool) -> float:
    """Seconds to load ``gguf``'s tokenizer and model into transformers and save them."""
    from transformers import AutoModelForCausalLM, AutoTokenizer

    start = time.perf_counter()
    with models.gguf_parsed_once() if once else contextlib.nullcontext():
        tok = AutoTokenizer.from_pretrained(str(gguf.parent), gguf_file=gguf.name)
        model = AutoModelForCausalLM.from_pretrained(str(gguf.parent), gguf_file=gguf.name)
    models.drop_gguf_quantizer(model)
    tok.save_pretrained(dest)
    model.save_pretrained(dest, safe_serialization=True)
    return time.perf_counter() - start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gguf", type=Path, default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    gguf = (args.gguf or models.default_model_path()).resolve()
    import transformers  # noqa: F401  (imported before either side is timed)

    gguf.read_bytes()  # the file in the page cache for both sides
    with tempfile.TemporaryDirectory() as tmp:
        base, once = Path(tmp) / "as-is", Path(tmp) / "parsed-once"
        t_base = convert(gguf, base, once=False)
        t_once = convert(gguf, once, once=True)
        names = sorted(p.name for p in base.iterdir())
        same = sorted(p.name for p in once.iterdir()) == names and all(
            filecmp.cmp(base / n, once / n, shallow=False) for n in names)
    out = {"gguf": gguf.name, "as_is_s": round(t_base, 1), "parsed_once_s": round(t_once, 1),
           "ratio": round(t_base / t_once, 2), "identical_files": same,
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{gguf.name} into an HF folder: as is {t_base:.1f} s, parsed once {t_once:.1f} s "
              f"({t_base / t_once:.2f}x); files identical: {same} ({out['machine']})")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
