"""The defaults a run takes when it names none: the combined reward's weights from
configs/rewards.yml, and for the bundled model the shipped adapter that learned its prompt."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from offline_llmrl import models
from offline_llmrl.build import build_backend, build_env
from offline_llmrl.config import TrainConfig, default_prompt, llm_options
from offline_llmrl.paths import data_dir
from offline_llmrl.rewards.step import default_weights
from offline_llmrl.training import train


def test_the_shipped_weights_are_the_files():
    table = yaml.safe_load((data_dir("configs") / "rewards.yml").read_text())["combined"]
    assert default_weights() == {k: float(table[k]) for k in ("a", "b", "c")}
    assert default_weights()["c"] == 3.0  # the safety screens' setting, not the paper's 1


def test_env_llm_takes_its_own_shipped_cost():
    table = yaml.safe_load((data_dir("configs") / "rewards.yml").read_text())["env-llm"]
    assert default_weights(None, "env-llm") == {"c": float(table["c"])} == {"c": 0.5}


def _rewards(cfg: TrainConfig, actions=(3, 1, 0, 4, 1, 2)):
    """(shaped reward, speed, crashed, the decision's best) per step of a rules-backend env."""
    env = build_env(cfg, build_backend(cfg))
    env.reset(seed=2)
    out = []
    for a in actions:
        _, r, term, trunc, info = env.step(a)
        v = env.unwrapped.vehicle
        out.append((r, v.speed, v.crashed, info))
        if term or trunc:
            break
    env.close()
    return out


def test_a_combined_run_without_weights_pays_the_shipped_c():
    """Every step's reward is sigmoid(a*v - b*crash + c*llm) with the file's a, b, c: with the
    LLM term 1 (the action was the rules' best) the reward moves by c, not by 1."""
    cfg = TrainConfig.from_dict({"backend": "rules", "reward": "combined",
                                 "env_config": {"duration": 6}, "progress_bar": False})
    w = default_weights()
    seen_llm = 0
    for r, speed, crashed, info in _rewards(cfg):
        v = min(max((speed - 20.0) / 10.0, 0.0), 1.0)
        llm = info["llm_reward"]
        seen_llm += llm == 1.0
        x = w["a"] * v - w["b"] * float(crashed) + w["c"] * llm
        assert r == pytest.approx(1.0 / (1.0 + math.exp(-x)), rel=1e-12)
    assert seen_llm  # the LLM term was paid at least once, so c was in the sums


def test_a_runs_summary_records_the_weights_it_trained_with(tmp_path):
    cfg = TrainConfig.from_dict({"backend": "rules", "reward": "combined", "timesteps": 16,
                                 "weights": {"c": 1.0}, "checkpoint_every": 0,
                                 "progress_bar": False,
                                 "hyperparams": {"learning_starts": 8, "buffer_size": 64,
                                                 "policy_kwargs": {"net_arch": [8]}}})
    train(cfg, tmp_path / "run")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["reward_weights"] == {**default_weights(), "c": 1.0}
    # config.yml keeps what was asked, so a resumed run asks the same
    assert yaml.safe_load((tmp_path / "run" / "config.yml").read_text())["reward"]["weights"] == {
        "c": 1.0}


def test_env_llm_pays_the_env_reward_less_c_off_the_answer_at_the_intersection(tmp_path):
    """On intersection-v0's own three actions every step is the env reward, less c where the
    agent did not take the rules' answer: never more than the env reward, so arriving (which ends
    the episode) is not paid less than waiting beside the LLM; the run records the c it paid."""
    base = {"env_id": "intersection-v0", "backend": "rules", "reward": "env-llm",
            "progress_bar": False}
    cfg = TrainConfig.from_dict({**base, "weights": {"c": 0.7}})
    paid_off = paid_on = 0
    for r, _speed, _crashed, info in _rewards(cfg, actions=(2, 2, 0, 1, 2, 2, 2, 0)):
        llm = info["llm_reward"]
        assert r == pytest.approx(info["env_reward"] - 0.7 * (1.0 - llm), rel=1e-12)
        assert r <= info["env_reward"]
        paid_off += llm == 0.0
        paid_on += llm == 1.0
    assert paid_off and paid_on  # both kinds of step were seen, so c was in the sums
    cfg = TrainConfig.from_dict({**base, "timesteps": 16, "checkpoint_every": 0,
                                 "hyperparams": {"learning_starts": 8, "buffer_size": 64,
                                                 "policy_kwargs": {"net_arch": [8]}}})
    train(cfg, tmp_path / "run")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["reward_weights"] == {"c": 0.5}


def test_env_llm_refuses_the_combined_rewards_other_weights(tmp_path):
    cfg = TrainConfig.from_dict({"backend": "rules", "reward": "env-llm", "weights": {"a": 2.0}})
    with pytest.raises(Exception, match="--a weighs the combined reward; env-llm takes --c only"):
        cfg.validate()


def test_the_bundled_model_takes_the_adapter_its_prompt_was_taught_on():
    if models.default_adapter_path() is None or models.default_adapter_path(
            models.RULES_ADAPTER_FILE) is None:
        pytest.skip("the shipped adapters are not in this installation")
    rules = str(models.default_adapter_path(models.RULES_ADAPTER_FILE))
    # the look-ahead-taught default reads its own prompt: nothing to add, the backend's default
    assert default_prompt(None, "llama") == models.DEFAULT_PROMPT == "adapter-lookahead-conservative"
    assert llm_options("llama", models.DEFAULT_PROMPT, {"n_threads": 2}) == {"n_threads": 2}
    assert llm_options("llama", "adapter-lookahead-aggressive", {}) == {}
    # an adapter-<style> prompt was learned by the rules-taught adapter: that one is loaded
    for prompt in ("adapter-default", "adapter-conservative", "adapter-aggressive"):
        assert llm_options("llama", prompt, {}) == {"adapter": rules}
    assert default_prompt(None, "llama", adapter=rules) == "adapter-default"
    # a named adapter, another model, or another backend: left as given
    assert llm_options("llama", "adapter-default", {"adapter": "none"}) == {"adapter": "none"}
    assert llm_options("llama", "adapter-default", {"model": "other.gguf"}) == {"model": "other.gguf"}
    assert llm_options("openai", "adapter-default", {}) == {}
    assert models.adapter_file_for(str(Path("prompts") / "adapter-default")) == models.RULES_ADAPTER_FILE
    assert models.adapter_file_for("default") == models.ADAPTER_FILE


def test_a_shipped_adapter_is_named_by_its_file_alone(tmp_path, monkeypatch):
    """A grid file shipped in the wheel names an adapter of models/adapters/ by its file name,
    wherever it is run from; a name that is neither a file nor a shipped adapter is refused."""
    from offline_llmrl.backends.llama import resolve_model

    mix = models.default_adapter_path("highway-135m-mix.gguf")
    if mix is None or not models.default_model_path().exists():
        pytest.skip("the mix adapter or the bundled model is not in this installation")
    monkeypatch.chdir(tmp_path)  # no such file here: the name can only mean the shipped one
    model, lora = resolve_model(None, "highway-135m-mix.gguf")
    # the adapter itself, or the file `models merge` folded it into (named by its hash)
    assert lora == mix or (lora is None and "highway-135m-mix-" in model.name)
    with pytest.raises(models.ModelError, match="file name of a shipped adapter"):
        resolve_model(None, "highway-135m-nope.gguf")
