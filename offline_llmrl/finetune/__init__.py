"""LoRA fine-tuning of the bundled model on a teacher's answers, exported as a llama.cpp adapter.

One idea per module, each importing only the ones above it:

- ``data``: state sampling and the train/held-out split, the adapter prompts and their styles,
  the teachers, and the examples rendered as the llama backend renders them; ``FinetuneError``.
- ``lora``: the Hugging Face copy of the GGUF base, tokenizing, and the LoRA training loop.
- ``export``: the LoRA as a GGUF adapter, or folded into a Hugging Face folder.
- ``check``: the export under llama.cpp against the PEFT model, and the held-out evaluation.
- ``pipeline``: ``finetune``, the whole run from states to report.

torch, transformers, peft, gguf and llama.cpp are imported inside the functions that use them,
so importing the package stays cheap.
"""

from __future__ import annotations

from offline_llmrl.finetune.pipeline import finetune

__all__ = ["finetune"]
