"""scripts/heldout_pairs.py: adapters asked the same prompts on a fine-tune's held-out states,
state by state, with intervals and the discordant pairs."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("heldout_pairs", ROOT / "scripts" / "heldout_pairs.py")
pairs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pairs)


def test_wilson_interval_and_exact_mcnemar():
    # 111 of 120: the interval the adapter card gives for the highway
    assert pairs.wilson(111, 120) == [0.864, 0.96]
    assert pairs.wilson(0, 10)[0] == 0.0 and pairs.wilson(10, 10)[1] == 1.0
    lo, hi = pairs.wilson(5, 10)
    assert lo < 0.5 < hi and round(lo + hi, 3) == 1.0  # symmetric about a half
    assert pairs.mcnemar_exact(0, 0) == 1.0
    assert pairs.mcnemar_exact(4, 3) == 1.0
    assert round(pairs.mcnemar_exact(8, 4), 3) == 0.388  # 2 * P(X <= 4), X ~ Bin(12, 1/2)
    assert round(pairs.mcnemar_exact(0, 6), 4) == 0.0312
    assert pairs.mcnemar_exact(3, 9) == pairs.mcnemar_exact(9, 3)


def test_a_folder_without_a_finished_fine_tune_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="run.json not found: pass the --work-dir"):
        pairs.main([str(tmp_path), "--adapters", "none"])


@pytest.mark.llama
def test_adapters_are_paired_state_by_state(tmp_path):
    pytest.importorskip("llama_cpp")
    from offline_llmrl.finetune.data import collect_mixed_states
    from offline_llmrl.finetune.pipeline import save_work
    from offline_llmrl.models import default_adapter_path, default_model_path

    if not default_model_path().exists() or default_adapter_path() is None:
        pytest.skip("bundled model or its adapter missing (offline-llmrl models fetch)")
    held = collect_mixed_states(8, ["highway-fast-v0", "intersection-v0"], seed=3)
    key = {"styles": ["adapter-lookahead-default"], "teacher": "lookahead",
           "teacher_prompt": None, "teacher_options": {}}
    save_work(tmp_path, key, [], held, [])
    with pytest.raises(SystemExit, match="no held-out state of merge-v0"):
        pairs.main([str(tmp_path), "--adapters", "none", "--envs", "merge-v0"])
    out, missed = tmp_path / "pairs.json", tmp_path / "misses.json"
    assert pairs.main([str(tmp_path), "--adapters", "highway-135m-lookahead.gguf,none",
                       "--threads", "2", "--out", str(out), "--misses", str(missed)]) == 0
    res = json.loads(out.read_text())
    assert set(res["envs"]) == {"highway-fast-v0", "intersection-v0"}
    assert "+highway-135m-lookahead.gguf:" in res["backends"]["highway-135m-lookahead.gguf"]
    for env, row in res["envs"].items():
        cell = row["adapter-lookahead-default"]
        a, b = cell["highway-135m-lookahead.gguf"], cell["none"]
        assert a["states"] == b["states"] == 4, env
        only = cell["paired"]
        # the discordant pairs are what the two agreement counts differ by
        assert (only["only highway-135m-lookahead.gguf"] - only["only none"]
                == a["agree"] - b["agree"]), env
        assert a["wilson95"] == pairs.wilson(a["agree"], 4)
    # every state an adapter gets wrong is listed once, with the prompt it was asked
    wrong = json.loads(missed.read_text())
    for env, row in res["envs"].items():
        for adapter in ("highway-135m-lookahead.gguf", "none"):
            cell = row["adapter-lookahead-default"][adapter]
            listed = [m for m in wrong if (m["adapter"], m["env"]) == (adapter, env)]
            assert len(listed) == cell["states"] - cell["agree"], (env, adapter)
            assert len({m["state"] for m in listed}) == len(listed)
    assert all(m["answer"] != m["teacher"] and "Actions, " in m["text"] for m in wrong)
