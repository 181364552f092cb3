"""Reward strategies: the formulas, and the numbers the shaping wrapper hands the agent."""

from __future__ import annotations

import math

import pytest

from offline_llmrl.backends.rules import RulesBackend, rank
from offline_llmrl.decision import Decision
from offline_llmrl.env import make_raw_env
from offline_llmrl.rewards import REWARDS, RewardError, reward_spec
from offline_llmrl.rewards import step as R
from offline_llmrl.rewards.shaping import make_shaped_env as make_env
from offline_llmrl.scene import Scene

D = Decision(best="FASTER", second="IDLE")


@pytest.mark.parametrize(("action", "expected"), [
    ("FASTER", 1.0), ("IDLE", 0.0), ("SLOWER", 0.0), ("LANE_LEFT", 0.0)])
def test_absolute(action, expected):
    assert R.absolute(action, D) == expected


@pytest.mark.parametrize(("action", "second", "expected"), [
    ("FASTER", "IDLE", 1.0), ("IDLE", "IDLE", 0.5), ("SLOWER", "IDLE", 0.0),
    ("IDLE", None, 0.0), ("FASTER", None, 1.0)])
def test_next_best(action, second, expected):
    assert R.next_best(action, Decision(best="FASTER", second=second)) == expected


@pytest.mark.parametrize(("x", "y"), [(0.0, 0.5), (1.5, 0.8175744761936437),
                                      (-1.0, 0.2689414213699951), (2.0, 0.8807970779778823)])
def test_sigmoid(x, y):
    assert R.sigmoid(x) == pytest.approx(y, rel=1e-12)
    assert R.sigmoid(x) + R.sigmoid(-x) == pytest.approx(1.0)


@pytest.mark.parametrize(("speed", "collision", "llm", "w", "expected"), [
    (25.0, False, 1.0, R.CombinedWeights(), 0.8175744761936437),  # sigmoid(0.5 + 1)
    (30.0, True, 0.0, R.CombinedWeights(), 0.5),  # sigmoid(1 - 1)
    (20.0, False, 0.0, R.CombinedWeights(), 0.5),
    (40.0, False, 1.0, R.CombinedWeights(), 0.8807970779778823),  # speed term clipped at 1
    (5.0, True, 0.0, R.CombinedWeights(), 0.2689414213699951),  # clipped at 0
    (27.5, True, 1.0, R.CombinedWeights(a=2.0, b=3.0, c=0.5), 0.2689414213699951),  # -1
    (15.0, False, 0.5, R.CombinedWeights(c=2.0, v_min=10.0, v_max=20.0), 0.8175744761936437),
])
def test_combined_known_values(speed, collision, llm, w, expected):
    """``sigmoid(a*clip((v-vmin)/(vmax-vmin)) - b*collision + c*llm)``."""
    assert R.combined(speed, collision, llm, w) == pytest.approx(expected, rel=1e-12)


def test_combined_is_monotone_and_bounded():
    """Faster, no crash and agreement each raise the reward; it stays in (0, 1)."""
    vals = [R.combined(v, c, llm) for v in (15, 22, 28, 35) for c in (False, True)
            for llm in (0.0, 0.5, 1.0)]
    assert all(0.0 < x < 1.0 for x in vals)
    assert R.combined(22, False, 1.0) > R.combined(22, False, 0.0)
    assert R.combined(22, False, 1.0) > R.combined(22, True, 1.0)
    assert R.combined(28, False, 0.0) > R.combined(22, False, 0.0)


@pytest.mark.parametrize(("reward", "llm", "answers", "per"), [
    ("env", False, 0, "step"), ("absolute", True, 1, "step"), ("next-best", True, 2, "step"),
    ("combined", True, 1, "step"), ("env-llm", True, 1, "step"), ("proxy", True, 0, "episode")])
def test_reward_registry(reward, llm, answers, per):
    spec = reward_spec(reward)
    assert spec is REWARDS[reward] and spec.name == reward
    assert (spec.needs_llm, spec.answers, spec.per) == (llm, answers, per)
    assert spec.mode == ("two" if answers == 2 else "one")


def test_unknown_reward_lists_the_registry():
    with pytest.raises(RewardError, match="unknown reward 'bogus'; choose one of " + ", ".join(REWARDS)):
        reward_spec("bogus")


ACTIONS = [3, 1, 0, 2, 4, 1, 3, 3, 0, 1, 2, 4]
CONFIG = {"duration": 10, "lanes_count": 3}


@pytest.mark.parametrize("overlap", [True, False], ids=["overlap", "inline"])
@pytest.mark.parametrize("reward", ["env", "absolute", "next-best", "combined", "env-llm"])
@pytest.mark.slow
def test_wrapper_numbers(reward, overlap):
    """Each step: raw reward kept in info, decision taken on the state before the step."""
    env = make_env("highway-fast-v0", CONFIG, RulesBackend(), reward, overlap=overlap)
    twin = make_raw_env("highway-fast-v0", CONFIG)
    env.reset(seed=7)
    twin.reset(seed=7)
    shaped_sum = env_sum = 0.0
    agree = steps = 0
    for a in ACTIONS:
        order = rank(Scene.from_env(env))
        _, shaped, term, trunc, info = env.step(a)
        _, raw, *_ = twin.step(a)
        vehicle = env.unwrapped.vehicle
        assert info["env_reward"] == pytest.approx(float(raw), abs=1e-12)
        assert info["shaped_reward"] == shaped
        name = env.unwrapped.action_type.actions[a]
        if reward == "env":
            assert shaped == info["env_reward"]
            assert "llm_best" not in info
        else:
            assert info["llm_best"] == order[0]
            agree += name == order[0]
            hit = 1.0 if name == order[0] else 0.0
            if reward == "absolute":
                assert shaped == hit
            elif reward == "next-best":
                assert info["llm_second"] == order[1]
                assert shaped == (hit or (0.5 if name == order[1] else 0.0))
            elif reward == "env-llm":
                c = R.default_weights(None, "env-llm")["c"]
                assert shaped == pytest.approx(info["env_reward"] - c * (1.0 - hit), rel=1e-12)
            else:
                v = min(max((vehicle.speed - 20.0) / 10.0, 0.0), 1.0)
                w = R.default_weights()
                expected = 1.0 / (1.0 + math.exp(-(w["a"] * v - w["b"] * float(vehicle.crashed)
                                                   + w["c"] * hit)))
                assert shaped == pytest.approx(expected, rel=1e-12)
        shaped_sum += shaped
        env_sum += info["env_reward"]
        steps += 1
        if term or trunc:
            st = info["episode_stats"]
            assert st["length"] == steps
            assert st["env_return"] == pytest.approx(env_sum)
            assert st["shaped_return"] == pytest.approx(shaped_sum)
            if reward != "env":
                assert st["llm_agreement"] == pytest.approx(agree / steps)
            break
    else:
        assert "episode_stats" not in info
    env.close()
    twin.close()


@pytest.mark.slow
def test_wrapper_weights_follow_the_env_speed_range():
    env = make_env("highway-fast-v0", {"reward_speed_range": [10, 15]}, RulesBackend(),
                   "combined")
    assert (env.weights.v_min, env.weights.v_max) == (10.0, 15.0)
    env.close()


@pytest.mark.parametrize(("reward", "backend", "match"), [
    ("bogus", RulesBackend(), "choose one of env, absolute, next-best, combined"),
    ("combined", None, "needs an LLM backend"),
    ("next-best", None, "needs an LLM backend"),
])
@pytest.mark.slow
def test_wrapper_rejects(reward, backend, match):
    with pytest.raises(RewardError, match=match):
        make_env("highway-fast-v0", {}, backend, reward)


@pytest.mark.slow
def test_wrapper_rejects_the_episode_reward_and_unknown_weights():
    with pytest.raises(RewardError, match="per episode"):
        make_env("highway-fast-v0", {}, RulesBackend(), "proxy")
    with pytest.raises(RewardError, match="unknown combined-reward weight.*use a, b, c"):
        make_env("highway-fast-v0", {}, RulesBackend(), "combined", weights={"d": 1.0})
