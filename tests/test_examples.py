"""Each script in examples/ runs at a tiny length with the rules backend."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SHORT = ["--duration", "4"]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_tested():
    tested = {"sb3_loop", "cleanrl_ppo", "custom_prompt", "custom_objective"}
    assert {p.stem for p in EXAMPLES.glob("*.py")} == tested


@pytest.mark.slow
def test_sb3_loop():
    res = _load("sb3_loop").main(["--backend", "rules", "--timesteps", "40", "--episodes", "1",
                                  *SHORT])
    assert res["episodes"] == 1 and res["eval_seed"] == 10_000


@pytest.mark.slow
def test_cleanrl_ppo(capsys):
    res = _load("cleanrl_ppo").main(["--backend", "rules", "--total-timesteps", "48",
                                     "--num-steps", "24", "--episodes", "1", *SHORT])
    assert res["episodes"] == 1
    assert "training episodes" in capsys.readouterr().out


@pytest.mark.slow
def test_cleanrl_ppo_applies_late_corrections(monkeypatch):
    """A correction handed out by the env lands on the reward of the step it names."""
    import torch

    ex = _load("cleanrl_ppo")
    seen: list[torch.Tensor] = []
    real_zeros_like = torch.zeros_like

    def spy(t, *a, **k):  # the advantages buffer is made from the final rewards
        seen.append(t.clone())
        return real_zeros_like(t, *a, **k)

    import offline_llmrl

    real_make_env = offline_llmrl.make_env

    def make_env(*a, **k):
        env = real_make_env(*a, **k)
        pending = [(3, 100.0)]  # step id 3: the third step of the rollout (ids start at 1)

        def take():  # handed out once step 3 is stored, as a late answer would be
            if env.t < 3:
                return []
            out = list(pending)
            pending.clear()
            return out
        env.take_corrections = take
        return env

    monkeypatch.setattr(offline_llmrl, "make_env", make_env)
    monkeypatch.setattr(ex.torch, "zeros_like", spy)
    ex.main(["--total-timesteps", "8", "--num-steps", "8", "--update-epochs", "1",
             "--episodes", "1", *SHORT])
    rewards = seen[0]
    assert rewards[2] > 100.0 and (rewards[[0, 1, 3]] < 100.0).all()


@pytest.mark.parametrize("backend", ["rules", "lookahead"])
def test_custom_prompt(tmp_path, backend):
    res = _load("custom_prompt").main(["--out", str(tmp_path / "truck"), "--backend", backend,
                                       "--steps", "12"])
    assert (res["style"], res["scene"], res["steps"]) == ("conservative", "compact", 12)
    assert (tmp_path / "truck" / "variant.yml").is_file()
    from offline_llmrl.prompts import PromptTemplate

    template = PromptTemplate.load(tmp_path / "truck")
    assert "heavy truck" in template.parts["rules"]
    assert template.parts["system"] == PromptTemplate.load("default").parts["system"]


def test_custom_objective(tmp_path):
    res = _load("custom_objective").main(["--out", str(tmp_path / "calm"), "--episodes", "2",
                                          *SHORT])
    assert res["objective"] == "calm" and len(res["verdicts"]) == 2
    assert set(res["verdicts"]) <= {"Yes", "No"}
    from offline_llmrl.rewards.objectives import Objective

    obj = Objective.load(tmp_path / "calm")
    assert obj.rule.max_lane_changes_per_min == 2 and "at most 2 lane changes" in obj.objective
    assert obj.question == Objective.load("conservative").question  # from the extended one
