"""scripts/heldout_pairs.py: adapters asked the same prompts on a fine-tune's held-out states,
state by state, with intervals and the discordant pairs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import load_script

pairs = load_script("heldout_pairs")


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


def _one_run(folder: Path, name: str, adapter: str, wrong: dict[str, list[int]], n: int) -> str:
    """A heldout_pairs output of one adapter on n highway states, and its misses file."""
    env = "highway-fast-v0"
    out = {"backends": {adapter: "id"}, "envs": {env: {
        v: {adapter: {"states": n, "agree": n - len(w)}} for v, w in wrong.items()}}}
    miss = [{"adapter": adapter, "env": env, "style": v, "state": i, "answer": "IDLE",
             "teacher": "SLOWER", "text": ""} for v, w in wrong.items() for i in w]
    (folder / f"{name}.json").write_text(json.dumps(out))
    (folder / f"{name}-misses.json").write_text(json.dumps(miss))
    return f"{folder / name}.json,{folder / name}-misses.json"


def test_two_runs_of_one_adapter_each_are_paired_state_by_state(tmp_path, capsys):
    """scripts/paired_misses.py: the states only one adapter gets right are counted by state
    index, summed over the sets; states both miss are no discordant pair."""
    pm = load_script("paired_misses")
    s1 = _one_run(tmp_path, "a1", "A", {"s": [0, 1]}, 10) + "," + \
        _one_run(tmp_path, "b1", "B", {"s": [1, 2, 3]}, 10)
    s2 = _one_run(tmp_path, "a2", "A", {"s": []}, 5) + "," + \
        _one_run(tmp_path, "b2", "B", {"s": [4]}, 5)
    out = tmp_path / "paired.json"
    assert pm.main(["--env", "highway-fast-v0", "--set", s1, "--set", s2, "--out", str(out)]) == 0
    c = json.loads(out.read_text())["styles"]["s"]
    # A misses {0, 1} and nothing; B misses {1, 2, 3} and {4}: only A right on 2, 3 and the
    # second set's 4; only B right on 0; both miss 1
    assert (c["states"], c["a"], c["b"], c["only_a"], c["only_b"]) == (15, 13, 11, 3, 1)
    assert c["mcnemar_exact_p"] == round(pairs.mcnemar_exact(3, 1), 4)
    bad = _one_run(tmp_path, "a3", "A", {"s": []}, 5) + "," + \
        _one_run(tmp_path, "b3", "B", {"s": []}, 6)
    with pytest.raises(SystemExit, match="hold other states"):
        pm.main(["--env", "highway-fast-v0", "--set", bad])
