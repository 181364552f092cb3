"""The public Python API: make_env, make_backend, evaluate, and what the package exports."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys
import types

import gymnasium as gym
import pytest
from stable_baselines3 import DQN
from stable_baselines3.common.monitor import Monitor

import offline_llmrl
from offline_llmrl import api
from offline_llmrl.build import build_backend, build_env, build_labeller
from offline_llmrl.config import TrainConfig
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.evaluation import EVAL_EPISODES, EVAL_SEED, evaluate_policy
from offline_llmrl.rewards.amortized import AmortizedLabeller
from offline_llmrl.rewards.proxy import ProxyRewardWrapper
from offline_llmrl.rewards.shaping import LLMRewardWrapper
from offline_llmrl.training import train

SHORT = {"duration": 4}


def test_public_names_resolve_and_are_documented():
    assert set(offline_llmrl.__all__) >= {"make_env", "make_backend", "evaluate"}
    for name in offline_llmrl.__all__:
        obj = getattr(offline_llmrl, name)
        if name != "__version__":
            assert inspect.getdoc(obj), f"{name} has no docstring"
    assert offline_llmrl.make_env is api.make_env
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        offline_llmrl.nothing_here  # noqa: B018


@pytest.mark.slow
def test_evaluate_is_the_function_and_evaluation_the_module():
    """One public name per thing: ``offline_llmrl.evaluate`` is the API's function, and the
    protocol's names live in ``offline_llmrl.evaluation``, in either import order."""
    from offline_llmrl import evaluation as EV

    assert EV is sys.modules["offline_llmrl.evaluation"]
    assert offline_llmrl.evaluate is api.evaluate and not isinstance(offline_llmrl.evaluate,
                                                                     types.ModuleType)
    assert EV.EVAL_SEED == EVAL_SEED == 10_000 and EV.EVAL_EPISODES == EVAL_EPISODES == 50
    assert set(EV.__all__) <= set(dir(EV)) and "evaluate" not in EV.__all__
    res = offline_llmrl.evaluate(lambda obs: 1, episodes=1, env_config=SHORT)
    assert res["episodes"] == 1 and res["eval_seed"] == EVAL_SEED
    code = ("import offline_llmrl.evaluation as m, offline_llmrl; "
            "assert callable(offline_llmrl.evaluate) and m.EVAL_SEED == 10000; "
            "assert offline_llmrl.evaluate(lambda o: 1, episodes=1, "
            "env_config={'duration': 2})['episodes'] == 1; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
    gone = subprocess.run([sys.executable, "-c", "import offline_llmrl.evaluate"],
                          capture_output=True, text=True, timeout=300)
    assert gone.returncode != 0 and "ModuleNotFoundError" in gone.stderr


@pytest.mark.slow
@pytest.mark.parametrize("module", ["offline_llmrl", "offline_llmrl.cli"])
def test_import_stays_light(module):
    """Neither the package nor the CLI imports the simulator, torch or SB3 before a command
    needs them: a call that stops at a bad argument answers without their start-up."""
    code = (f"import sys, {module}; "
            "print(sorted(m for m in ('torch', 'stable_baselines3', 'highway_env', "
            "'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


def _chain(env: gym.Env) -> list[type]:
    out = []
    while isinstance(env, gym.Wrapper):
        out.append(type(env))
        env = env.env
    return out


@pytest.mark.slow
def test_make_env_is_trains_env():
    """The defaults and the wrappers of ``train``'s env for the same settings."""
    env = offline_llmrl.make_env(env_config=SHORT)
    cfg = TrainConfig.from_dict({"env_config": SHORT})
    backend = build_backend(cfg)
    ref = build_env(cfg, backend, build_labeller(cfg, backend))
    try:
        assert isinstance(env, gym.Env) and isinstance(env, LLMRewardWrapper)
        assert _chain(env)[:2] == _chain(ref)[:2] == [LLMRewardWrapper, Monitor]
        for attr in ("reward", "mode", "weights"):
            assert getattr(env, attr) == getattr(ref, attr), attr
        assert env.reward == TrainConfig().reward.name == "combined"
        assert env.prompt.name == ref.prompt.name == TrainConfig().llm.prompt == "paper"
        assert env.backend.name == "rules" and env.labeller is None
        obs, _ = env.reset(seed=0)
        ref_obs, _ = ref.reset(seed=0)
        assert (obs == ref_obs).all()
        for _ in range(3):
            a = env.action_space.sample()
            step, ref_step = env.step(a), ref.step(a)
            assert step[1] == ref_step[1]  # the same shaped reward
            assert step[4]["llm_best"] == ref_step[4]["llm_best"]
            assert step[4]["env_reward"] == ref_step[4]["env_reward"]
            if step[2] or step[3]:
                break
    finally:
        env.close()
        ref.close()


@pytest.mark.slow
def test_make_env_options_reach_the_config():
    cfg = api.make_config("highway-fast-v0", backend="lookahead", reward="next-best",
                          prompt="conservative", weights={"c": 2.0}, seed=3,
                          settings={"llm": {"overlap": False}, "checkpoint_every": 0})
    assert (cfg.llm.backend, cfg.reward.name, cfg.llm.prompt) == ("lookahead", "next-best",
                                                                  "conservative")
    assert cfg.reward.weights == {"c": 2.0} and cfg.seed == 3
    assert cfg.llm.overlap is False and cfg.checkpoint_every == 0 and cfg.llm.cache is True
    env = offline_llmrl.make_env(backend="rules", prompt="aggressive", weights={"c": 3.0},
                                 env_config=SHORT)
    try:
        assert env.prompt.style == "aggressive" and env.weights.c == 3.0
    finally:
        env.close()


@pytest.mark.slow
def test_make_env_refuses_bad_input():
    with pytest.raises(OfflineLLMRLError, match="unknown reward 'combind'"):
        offline_llmrl.make_env(reward="combind")
    with pytest.raises(OfflineLLMRLError, match="takes no option 'n_threads'"):
        offline_llmrl.make_env(backend="rules", n_threads=2)
    with pytest.raises(OfflineLLMRLError, match="llm-budget"):
        offline_llmrl.make_env(backend="rules", llm_budget=2.0)


@pytest.mark.slow
def test_make_env_proxy():
    env = offline_llmrl.make_env(reward="proxy", backend="rules", objective="aggressive",
                                 env_config=SHORT)
    try:
        assert isinstance(env, ProxyRewardWrapper) and env.objective.name == "aggressive"
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(1)
            done = terminated or truncated
        assert info["proxy"]["verdict"] in ("Yes", "No")
    finally:
        env.close()


@pytest.mark.slow
def test_make_env_amortized_for_a_model_backend():
    """A model backend under the default budget gets the reward student, as in ``train``."""
    pytest.importorskip("openai")
    url = "http://127.0.0.1:9/v1"  # never asked: nothing is stepped, nothing warmed up
    env = offline_llmrl.make_env(backend="openai", base_url=url, env_config=SHORT,
                                 settings={"llm": {"cache": False, "warmup_labels": 0}})
    try:
        assert isinstance(env.labeller, AmortizedLabeller)
        assert env.labeller.budget == pytest.approx(0.05)
    finally:
        env.close()
    env = offline_llmrl.make_env(backend="openai", base_url=url, llm_budget=1.0,
                                 settings={"llm": {"cache": False}}, env_config=SHORT)
    try:
        assert env.labeller is None  # the paper's way: every step asked
    finally:
        env.close()


def test_make_backend():
    b = offline_llmrl.make_backend("rules", prompt="conservative")
    assert b.name == "rules" and b.style == "conservative"
    assert offline_llmrl.make_backend("none") is None
    with pytest.raises(OfflineLLMRLError, match="unknown backend 'rule'"):
        offline_llmrl.make_backend("rule")


@pytest.mark.slow
def test_evaluate_model_callable_and_run(tmp_path):
    env = offline_llmrl.make_env(env_config=SHORT)
    model = DQN("MlpPolicy", env, learning_starts=10, buffer_size=200,
                policy_kwargs={"net_arch": [8]}, seed=0)
    env.close()
    by_model = offline_llmrl.evaluate(model, episodes=2, env_config=SHORT)
    by_callable = offline_llmrl.evaluate(
        lambda obs: int(model.predict(obs, deterministic=True)[0]), episodes=2, env_config=SHORT)
    assert by_model == by_callable
    assert [r["seed"] for r in by_model["per_episode"]] == [EVAL_SEED, EVAL_SEED + 1]
    with pytest.raises(OfflineLLMRLError, match="unknown style"):
        offline_llmrl.evaluate(model, episodes=1, style="calm")
    with pytest.raises(TypeError, match="run folder"):
        offline_llmrl.evaluate(42)

    cfg = TrainConfig.from_dict({"timesteps": 20, "env_config": SHORT, "checkpoint_every": 0,
                                 "progress_bar": False, "reward": {"name": "env"},
                                 "llm": {"backend": "none"},
                                 "hyperparams": {"learning_starts": 10, "buffer_size": 200,
                                                 "policy_kwargs": {"net_arch": [8]}}})
    train(cfg, tmp_path / "run", argv=["test"])
    ev = importlib.import_module("offline_llmrl.evaluation")
    assert offline_llmrl.evaluate(tmp_path / "run", episodes=2) == ev.evaluate_run(tmp_path / "run",
                                                                                  2)
    assert offline_llmrl.evaluate(str(tmp_path / "run"), episodes=1)["episodes"] == 1


@pytest.mark.slow
def test_evaluate_policy_is_the_protocol():
    """The API's evaluate is ``evaluate_policy`` on the raw env, nothing added."""
    from offline_llmrl.env import make_raw_env

    env = make_raw_env("highway-fast-v0", SHORT)
    try:
        ref = evaluate_policy(lambda obs: 3, env, 2, EVAL_SEED)
    finally:
        env.close()
    assert offline_llmrl.evaluate(lambda obs: 3, episodes=2, env_config=SHORT) == ref


class _Same(gym.ObservationWrapper):
    """An observation wrapper of a user's own that changes nothing; it records its close."""

    closed = False

    def observation(self, observation):
        return observation

    def close(self):
        self.closed = True
        super().close()


def _reads_obs(obs) -> int:
    """A policy that acts on what it sees (the first neighbour's lateral offset)."""
    return int(abs(float(obs.reshape(-1)[7]) * 100)) % 5


def test_evaluate_plays_an_env_of_your_own_under_the_protocol():
    """A gymnasium env under a user's wrapper, or a function that makes one: the same protocol
    (episode i from seed 10000 + i, every episode kept, the same figures); with a wrapper that
    changes nothing, the result is the env id's to the last figure."""
    from offline_llmrl.env import make_raw_env

    by_id = offline_llmrl.evaluate(_reads_obs, "highway-fast-v0", episodes=2, env_config=SHORT)
    env = _Same(make_raw_env("highway-fast-v0", SHORT))
    try:
        assert offline_llmrl.evaluate(_reads_obs, env, episodes=2) == by_id
        assert not env.closed  # yours to close
    finally:
        env.close()
    made: list[_Same] = []

    def make() -> gym.Env:
        made.append(_Same(make_raw_env("highway-fast-v0", SHORT)))
        return made[-1]

    assert offline_llmrl.evaluate(_reads_obs, make, episodes=2) == by_id
    assert len(made) == 1 and made[0].closed
    assert offline_llmrl.evaluate(_reads_obs, env_id="highway-fast-v0", episodes=2,
                                  env_config=SHORT) == by_id

    # a wrapper that changes what the agent sees: a model that reads a flat vector
    flat = gym.wrappers.FlattenObservation(make_raw_env("highway-fast-v0", SHORT))
    try:
        model = DQN("MlpPolicy", flat, learning_starts=10, buffer_size=200,
                    policy_kwargs={"net_arch": [8]}, seed=0)
        seen: list[tuple[int, ...]] = []

        def flat_policy(obs) -> int:
            seen.append(obs.shape)
            return int(model.predict(obs, deterministic=True)[0])

        res = offline_llmrl.evaluate(flat_policy, flat, episodes=2)
        assert offline_llmrl.evaluate(model, flat, episodes=2) == res
    finally:
        flat.close()
    assert set(seen) == {(25,)}
    assert [r["seed"] for r in res["per_episode"]] == [EVAL_SEED, EVAL_SEED + 1]
    assert set(res) == set(by_id) and res["episodes"] == 2
    assert sum(r["length"] for r in res["per_episode"]) == len(seen)


def test_evaluate_refuses_what_the_protocol_cannot_play():
    from offline_llmrl.env import make_raw_env

    shaped = offline_llmrl.make_env(backend="rules", env_config=SHORT)
    try:
        with pytest.raises(OfflineLLMRLError, match="pays the LLM-shaped reward"):
            offline_llmrl.evaluate(_reads_obs, _Same(shaped), episodes=1)
    finally:
        shaped.close()
    env = make_raw_env("highway-fast-v0", SHORT)
    try:
        with pytest.raises(OfflineLLMRLError, match="env_config sets up an env id"):
            offline_llmrl.evaluate(_reads_obs, env, episodes=1, env_config={"duration": 2})
    finally:
        env.close()
    cartpole = gym.make("CartPole-v1")
    with pytest.raises(OfflineLLMRLError, match="is not a highway-env env"):
        offline_llmrl.evaluate(lambda obs: 0, cartpole, episodes=1)
    cartpole.close()
    with pytest.raises(OfflineLLMRLError, match="a function that makes one, not int"):
        offline_llmrl.evaluate(_reads_obs, lambda: 42, episodes=1)
    with pytest.raises(OfflineLLMRLError, match="not both"):
        offline_llmrl.evaluate(_reads_obs, "highway-v0", env_id="highway-fast-v0")
