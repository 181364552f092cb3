"""scripts/reward_terms.py on a tiny trained two-way-v0 run: the env's weighted terms add up
to each episode's return (two-way-v0 does not normalize), and the replay matches eval.json."""

from __future__ import annotations

import json

import pytest
from conftest import load_script

from offline_llmrl.experiments import grid as X
from offline_llmrl.experiments.runner import run_grid

reward_terms = load_script("reward_terms")

TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 16, "buffer_size": 500,
        "batch_size": 8}


@pytest.fixture(scope="module")
def grid_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("terms")
    grid = X.parse_grid({
        "name": "terms", "seeds": [0], "episodes": 3, "video": False,
        "defaults": {"timesteps": 60, "env_id": "two-way-v0", "hyperparams": TINY},
        "cells": [{"name": "dqn-env", "reward": {"name": "env"}, "llm": {"backend": "none"}}],
    }, "terms.yml")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(root / "decisions.sqlite"))
        result = run_grid(grid, root / "out", log=lambda _: None)
    assert not result.failures
    return root / "out"


def test_the_terms_add_up_to_the_return_of_each_evaluated_episode(grid_dir):
    run = grid_dir / "cells" / "dqn-env__seed0"
    saved = json.loads((run / "eval.json").read_text())
    got = reward_terms.run_terms(run)
    assert got["max_return_drift"] == 0.0
    assert len(got["episodes"]) == saved["episodes"] == 3
    for ep, rec in zip(got["episodes"], saved["per_episode"], strict=True):
        assert set(ep) == {"return", "high_speed_reward", "left_lane_reward"}
        assert ep["return"] == rec["return"]
        assert ep["high_speed_reward"] + ep["left_lane_reward"] == pytest.approx(ep["return"])
        assert ep["high_speed_reward"] > 0  # the ego drives: some speed term every episode


def test_a_cell_without_released_runs_is_named(grid_dir, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["reward_terms.py", str(grid_dir), "--cells", "nope"])
    with pytest.raises(SystemExit) as e:
        reward_terms.main()
    assert "no released run of cell 'nope'" in str(e.value)


def test_the_teacher_count_matches_the_evaluations_own_rules_agreement(grid_dir):
    # eval.json's rules_agreement is the default rules driver's, counted during evaluation: the
    # replay asks the same teacher on the same states, so the shares must match episode by episode
    run = grid_dir / "cells" / "dqn-env__seed0"
    saved = json.loads((run / "eval.json").read_text())
    got = reward_terms.run_terms(run, reward_terms.teacher_of("rules-default"))
    for ep, rec in zip(got["episodes"], saved["per_episode"], strict=True):
        assert ep["steps"] == rec["length"]
        assert 0 <= ep["stopped_steps"] <= ep["steps"]
        agree = ep["agree_stopped"] + ep["agree_moving"]
        assert agree / ep["steps"] == pytest.approx(rec["rules_agreement"])
        assert ep["agree_stopped"] <= ep["stopped_steps"]
        assert ep["return"] == rec["return"]  # asking the teacher leaves the episode as it was


def test_an_unknown_teacher_is_named_with_the_choices():
    with pytest.raises(SystemExit) as e:
        reward_terms.teacher_of("lookahead-brave")
    assert "unknown teacher 'lookahead-brave'" in str(e.value) and "conservative" in str(e.value)
