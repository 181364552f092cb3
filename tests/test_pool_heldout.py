"""scripts/pool_heldout.py: one adapter's held-out agreement summed over several held-out sets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import load_script

pooled = load_script("pool_heldout")

STYLES = ("adapter-lookahead-default", "adapter-lookahead-conservative")


def report(path: Path, rows: dict[str, tuple[int, list[float]]]) -> Path:
    path.write_text(json.dumps({"eval_by_env": {
        env: {"states": n, "styles": {v: {"agreement": a} for v, a in zip(STYLES, agr, strict=True)}}
        for env, (n, agr) in rows.items()}}))
    return path


def pairs(path: Path, adapter: str, rows: dict[str, tuple[int, list[int]]]) -> Path:
    path.write_text(json.dumps({"envs": {
        env: {v: {adapter: {"states": n, "agree": k}, "other.gguf": {"states": n, "agree": 0}}
              for v, k in zip(STYLES, ks, strict=True)}
        for env, (n, ks) in rows.items()}}))
    return path


def test_sets_are_summed_state_by_state_and_the_short_cells_named(tmp_path, capsys):
    a = report(tmp_path / "r.json", {"merge-v0": (44, [42 / 44, 40 / 44]),
                                     "exit-v0": (96, [91 / 96, 92 / 96])})
    b = pairs(tmp_path / "p.json", "mix7.gguf", {"merge-v0": (66, [64, 66]),
                                                 "exit-v0": (64, [63, 60])})
    out = tmp_path / "pooled.json"
    assert pooled.main(["--adapter", "mix7.gguf", "--report", str(a), "--pairs", str(b),
                        "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    merge = res["envs"]["merge-v0"]
    # 40 of 44 and 66 of 66: 106 of 110, where the first set alone read 0.909
    assert merge[STYLES[1]]["agree"] == 106 and merge[STYLES[1]]["states"] == 110
    assert merge[STYLES[1]]["agreement"] == 0.964
    assert res["envs"]["exit-v0"][STYLES[0]]["agree"] == 154  # 91 + 63 of 160: 0.9625
    lo, hi = res["envs"]["exit-v0"][STYLES[1]]["wilson95"]
    assert lo < 152 / 160 < hi  # 92 + 60
    assert res["envs"]["all"][STYLES[0]]["states"] == 270
    assert res["envs"]["all"][STYLES[0]]["agree"] == 42 + 91 + 64 + 63
    assert res["below_target"] == []
    assert "below 0.95: none" in capsys.readouterr().out
    # the other adapter of the same file, at 0 of every set's states, is short everywhere
    assert pooled.main(["--adapter", "other.gguf", "--pairs", str(b), "--target", "0.95"]) == 0
    assert "below 0.95: merge-v0 adapter-lookahead-default" in capsys.readouterr().out


def test_an_adapter_the_pairs_file_did_not_ask_is_refused(tmp_path):
    b = pairs(tmp_path / "p.json", "mix7.gguf", {"merge-v0": (10, [9, 9])})
    with pytest.raises(SystemExit, match="no answers of mix6.gguf; it asked mix7.gguf, other.gguf"):
        pooled.main(["--adapter", "mix6.gguf", "--pairs", str(b)])
