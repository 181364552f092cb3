"""Folding a LoRA adapter into its base GGUF: the merged model answers as the adapter applied at
load does, the llama backend finds it, and bad adapters give one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("llama_cpp", reason="the llama extra is not installed")
gguf = pytest.importorskip("gguf", reason="gguf is not installed")

from offline_llmrl.backends.llama import LlamaBackend  # noqa: E402
from offline_llmrl.finetune.check import last_logits_llama  # noqa: E402
from offline_llmrl.finetune.data import HOLDOUT_SEED, prefill_for  # noqa: E402
from offline_llmrl.merge import MERGED_KEY, merge_lora, merged_path  # noqa: E402
from offline_llmrl.models import (  # noqa: E402
    DEFAULT_PROMPT,
    ModelError,
    default_adapter_path,
    default_model_path,
    sha256_file,
)
from offline_llmrl.probe import sample_states  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402

pytestmark = pytest.mark.slow  # loads the bundled model or trains: the slow tier


@pytest.fixture(scope="module")
def shipped():
    base, adapter = default_model_path(), default_adapter_path()
    if adapter is None or not base.exists():
        pytest.skip("no shipped adapter or bundled model")
    return base, adapter


@pytest.fixture(scope="module")
def merged_beside_base(shipped, tmp_path_factory):
    """The bundled base linked into a fresh folder, with the shipped adapter merged beside it."""
    base, adapter = shipped
    folder = tmp_path_factory.mktemp("merged")
    link = folder / base.name
    link.symlink_to(base.resolve())
    return link, merge_lora(link, adapter)


def test_merged_file_is_named_by_the_adapter_and_records_it(shipped, merged_beside_base):
    base, adapter = shipped
    link, merged = merged_beside_base
    assert merged == merged_path(link, adapter, link.parent)
    assert sha256_file(adapter)[:8] in merged.name
    reader = gguf.GGUFReader(str(merged))
    assert reader.fields[MERGED_KEY].contents() == sha256_file(adapter)
    base_tensors = {t.name: t for t in gguf.GGUFReader(str(base)).tensors}
    types = {t.name: t.tensor_type.name for t in reader.tensors}
    assert set(types) == set(base_tensors)
    assert types["blk.0.attn_q.weight"] == "Q8_0"
    # tensors the adapter does not touch are copied byte for byte
    norm = next(t for t in reader.tensors if t.name == "blk.3.attn_norm.weight")
    assert np.array_equal(norm.data, base_tensors["blk.3.attn_norm.weight"].data)


def test_backend_loads_the_merged_file_and_answers_as_the_adapter_at_load(merged_beside_base):
    link, merged = merged_beside_base
    fast = LlamaBackend(link)
    assert fast.merged_path == merged and fast.model_id.endswith("+merged")
    slow = LlamaBackend(link, merged=False)
    assert slow.merged_path is None and slow.adapter_path == fast.adapter_path
    plain = LlamaBackend(link, adapter="none")
    template = PromptTemplate.load(DEFAULT_PROMPT)
    gaps, moved, same = [], [], 0
    scenes = sample_states(12, seed=HOLDOUT_SEED)
    for scene in scenes:
        request = template.render(scene, "IDLE")
        same += fast.decide(request).best == slow.decide(request).best
        ctx = fast.format_chat(request.messages) + prefill_for(request.allowed)
        lf, ls = last_logits_llama(fast, ctx), last_logits_llama(slow, ctx)
        gaps.append(np.abs(lf - ls).max())
        moved.append(np.abs(lf - last_logits_llama(plain, ctx)).max())
    # Q8_0 rounding of the merged weights against the Q4_1 base with f16 LoRA: measured <= 1.0,
    # while the adapter itself moves the logits by several units
    assert max(gaps) < 2.0
    # a near tie may fall the other way under the different rounding; measured 11-12 of 12
    assert same >= len(scenes) - 2
    assert min(moved) > 2 * max(gaps)


def test_not_a_lora_adapter_is_refused(shipped, tmp_path):
    base, _ = shipped
    with pytest.raises(ModelError, match="not a LoRA adapter"):
        merge_lora(base, base, tmp_path / "x.gguf")
    assert not list(tmp_path.iterdir())


def test_adapter_for_another_model_is_refused(shipped, tmp_path):
    base, _ = shipped
    bad = tmp_path / "bad.gguf"
    w = gguf.GGUFWriter(str(bad), "llama")
    w.add_type(gguf.GGUFType.ADAPTER)
    w.add_string(gguf.Keys.Adapter.TYPE, "lora")
    w.add_float32(gguf.Keys.Adapter.LORA_ALPHA, 16.0)
    w.add_tensor("blk.99.attn_q.weight.lora_a", np.zeros((8, 576), np.float32))
    w.add_tensor("blk.99.attn_q.weight.lora_b", np.zeros((576, 8), np.float32))
    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()
    with pytest.raises(ModelError, match="blk.99.attn_q.weight"):
        merge_lora(base, bad, tmp_path / "out.gguf")
    assert not (tmp_path / "out.gguf").exists()


def test_cli_merge_names_a_missing_adapter(tmp_path):
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "offline_llmrl.cli", "models", "merge",
                          "--adapter", str(tmp_path / "none.gguf")], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "none.gguf" in res.stderr
