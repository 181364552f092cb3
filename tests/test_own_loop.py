"""A loop of your own: ``make_env`` under SB3 with ``DeferredLabels``, and the env's checks.

The late-answering backend is the bundled model under the amortized labeller: its answers take
a large part of a second while an env step takes milliseconds, so they reach the env after
their step and become corrections.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import offline_llmrl
from offline_llmrl.build import shaped_envs
from offline_llmrl.env import make_raw_env
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.rewards.shaping import LLMRewardWrapper
from offline_llmrl.training import DeferredLabels, DeferredRolloutBuffer

SHORT = {"duration": 10}
DQN_TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500}
PPO_TINY = {"policy_kwargs": {"net_arch": [8]}, "n_steps": 32, "batch_size": 32, "n_epochs": 1}
# the model asked on about a fifth of the steps (most of them audits, which always ask), so a
# run of 96 steps has a dozen or more answers that come after their step
LATE = {"llm_budget": 0.5, "settings": {"llm": {"audit": 0.3}}}


def _llama() -> None:
    pytest.importorskip("llama_cpp")
    from offline_llmrl.models import default_model_path

    if not default_model_path().exists():
        pytest.skip("bundled model missing (offline-llmrl models fetch)")


def _model(algo: str, env, **hp):
    if algo == "dqn":
        return DQN("MlpPolicy", env, seed=0, verbose=0, **{**DQN_TINY, **hp})
    return PPO("MlpPolicy", env, seed=0, verbose=0, **{**PPO_TINY, **hp})


class Ledger(BaseCallback):
    """Each env's paid reward per step with the buffer position SB3 stores it at, and every
    correction the envs hand out, by env and step; for PPO, each rollout's stored rewards
    checked once SB3 has computed its advantages. Placed after ``DeferredLabels``, whose
    wrappers it reads."""

    def __init__(self, deferred: DeferredLabels) -> None:
        super().__init__()
        self.deferred = deferred
        self.paid: list[tuple[int, int, float, int, bool]] = []  # env, step, paid, pos, bootstrapped
        self.deltas: dict[tuple[int, int], float] = {}
        self.handed = 0  # corrections the envs handed out
        self.rollout: list[tuple[int, int, float, int, bool]] = []
        self.checked = 0

    def _init_callback(self) -> None:
        for i, env in enumerate(self.deferred.envs):
            take = env.take_corrections

            def logged(i=i, take=take):
                out = take()
                self.handed += len(out)
                for t, d in out:
                    self.deltas[(i, t)] = self.deltas.get((i, t), 0.0) + d
                return out

            env.take_corrections = logged

    def _buffer(self):
        return getattr(self.model, "replay_buffer", None) or self.model.rollout_buffer

    def _on_rollout_start(self) -> None:
        self.rollout = []

    def _on_step(self) -> bool:
        pos = self._buffer().pos  # where this step's transitions go next
        for i, (env, info, done) in enumerate(zip(self.deferred.envs, self.locals["infos"],
                                                  self.locals["dones"], strict=True)):
            # PPO adds gamma * V(s_T) to the stored reward of a truncated step
            boot = bool(done) and info.get("TimeLimit.truncated", False)
            row = (i, env.t, float(info["shaped_reward"]), pos, boot)
            self.paid.append(row)
            self.rollout.append(row)
        return True

    def _on_rollout_end(self) -> None:
        buffer = getattr(self.model, "rollout_buffer", None)
        if getattr(self.model, "replay_buffer", None) is not None or buffer is None:
            return
        for i, t, paid, pos, boot in self.rollout:  # the advantages were computed from these
            if not boot:
                assert buffer.rewards[pos, i] == pytest.approx(
                    paid + self.deltas.get((i, t), 0.0), abs=1e-5), (i, t)
                self.checked += 1

    def check_replay(self) -> int:
        buf = self.model.replay_buffer
        for i, t, paid, pos, _ in self.paid:
            assert buf.rewards[pos, i] == pytest.approx(paid + self.deltas.get((i, t), 0.0),
                                                        abs=1e-5), (i, t)
        return len(self.paid)


def _late_answers(env) -> tuple[int, object]:
    """The model's answers that came after their step: its calls less those in time."""
    lab = shaped_envs(env)[0].labeller
    assert lab is not None, "the model backend runs amortized"
    return lab.calls - lab.answered_in_time, lab


# each algorithm with one env and two, each on both simulators: in the default tier PPO on one
# env of the default simulator and DQN on two of highway-env's, the rest in the slow tier
FAST = [("ppo", 1, "envpool"), ("dqn", 2, "highway-env")]
CASES = FAST + [pytest.param(a, n, s, marks=pytest.mark.slow)
                for a in ("dqn", "ppo") for n in (1, 2) for s in ("envpool", "highway-env")
                if (a, n, s) not in FAST]


@pytest.mark.llama
@pytest.mark.parametrize(("algo", "n_envs", "sim"), CASES)
def test_deferred_labels_finds_the_envs_and_applies_every_late_answer(algo, n_envs, sim):
    """``DeferredLabels()`` with no argument, on the env ``make_env`` gives (one env, or a
    vectorized env of two): corrections are applied (PPO's rollout buffer gets its hook
    without ``rollout_buffer_class``), each to the stored reward of the step and env column it
    belongs to, and every late answer is in one count."""
    _llama()
    env = offline_llmrl.make_env(backend="llama", sim=sim, env_config=SHORT,
                                 settings={**LATE["settings"], "n_envs": n_envs},
                                 llm_budget=LATE["llm_budget"])
    try:
        model = _model(algo, env)
        deferred = DeferredLabels()
        ledger = Ledger(deferred)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model.learn(96, callback=[deferred, ledger])
        late, lab = _late_answers(env)
        assert deferred.envs == shaped_envs(env) and len(deferred.envs) == n_envs
        assert late > 0 and deferred.applied > 0
        c = deferred.counters()
        assert c["deferred_applied"] + c["deferred_expired"] + c["deferred_unused"] == late
        # what the envs handed out, each once: applied, or too late for its transition
        assert ledger.handed == deferred.applied + deferred.expired + deferred.unused
        assert {i for i, _ in ledger.deltas} == set(range(n_envs)) or n_envs == 1
        if algo == "dqn":
            assert ledger.check_replay() == 96
        else:
            assert isinstance(model.rollout_buffer, DeferredRolloutBuffer)
            assert ledger.checked > 0
            assert c["deferred_unused"] == 0 and c["deferred_expired"] == 0
        lost = [w for w in caught if "DeferredLabels" in str(w.message)]
        assert bool(lost) == bool(c["deferred_expired"] + c["deferred_unused"])
        assert not lab._pending  # nothing left out at the end of learn
    finally:
        env.close()


@pytest.mark.llama
def test_answers_that_outlive_their_transition_are_counted_and_warned_about():
    """A replay buffer of one transition per env: every late answer finds its transition gone.
    None is applied, each is counted as expired, and the end of ``learn`` says so in one line."""
    _llama()
    env = offline_llmrl.make_env(backend="llama", env_config=SHORT, **LATE)
    try:
        model = _model("dqn", env, buffer_size=1)
        deferred = DeferredLabels([env])  # the explicit form still works
        with pytest.warns(UserWarning, match=r"DeferredLabels: (\d+) of \1 late answers changed "
                                             r"no stored reward \(\1 expired"):
            model.learn(64, callback=deferred)
        late, _ = _late_answers(env)
        assert late > 0
        assert deferred.counters() == {"deferred_applied": 0, "deferred_expired": late,
                                       "deferred_unused": 0}
    finally:
        env.close()


def test_deferred_labels_takes_a_vectorized_env_and_wrappers_of_your_own():
    """``DeferredLabels([venv])`` with ``make_env``'s two envs (an IndexError before) finds both
    wrappers; so does ``DeferredLabels()`` through an observation wrapper of your own; nothing
    comes late from the rules backend, so nothing is counted and nothing is said."""
    venv = offline_llmrl.make_env(backend="rules", env_config={"duration": 4},
                                  settings={"n_envs": 2})
    try:
        deferred = DeferredLabels([venv])
        assert deferred.envs == shaped_envs(venv) and len(deferred.envs) == 2
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no warning at the end of learn
            _model("dqn", venv).learn(16, callback=deferred)
        assert deferred.newest == [w.t for w in deferred.envs] == [8, 8]
        assert deferred.counters() == {"deferred_applied": 0, "deferred_expired": 0,
                                       "deferred_unused": 0}
    finally:
        venv.close()

    class Scaled(gym.ObservationWrapper):
        def observation(self, observation):
            return observation * 2.0

    env = Scaled(offline_llmrl.make_env(backend="rules", env_config={"duration": 4}))
    try:
        deferred = DeferredLabels()
        model = _model("ppo", env, n_steps=8, batch_size=8)
        model.learn(8, callback=deferred)
        assert deferred.envs == [env.env] and isinstance(env.env, LLMRewardWrapper)
        assert isinstance(model.rollout_buffer, DeferredRolloutBuffer)
        assert model.rollout_buffer.before_returns == deferred.finish_rollout
        assert deferred.envs[0].t == 8
    finally:
        env.close()


def test_deferred_labels_refuses_an_env_without_shaping():
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = make_raw_env("highway-fast-v0", {"duration": 4})
    try:
        with pytest.raises(OfflineLLMRLError, match="holds no shaping wrapper"):
            _model("dqn", env).learn(4, callback=DeferredLabels())
    finally:
        env.close()
    shaped = offline_llmrl.make_env(backend="rules", env_config={"duration": 4})
    venv = DummyVecEnv([lambda: offline_llmrl.make_env(backend="rules",
                                                       env_config={"duration": 4})] * 2)
    try:
        with pytest.raises(OfflineLLMRLError, match="1 shaping wrappers for the model's 2 envs"):
            _model("dqn", venv).learn(4, callback=DeferredLabels([shaped]))
    finally:
        shaped.close()
        venv.close()


def test_deferred_rollout_buffer_installs_on_any_rollout_buffer():
    """The hook is added in place, keeping the buffer's own kind (a ``DictRolloutBuffer`` of a
    dict observation stays one) and its contents."""
    box = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    act = gym.spaces.Discrete(2)
    for kind, obs in ((RolloutBuffer, box), (DictRolloutBuffer, gym.spaces.Dict({"x": box}))):
        buf = kind(4, obs, act, n_envs=1)
        buf.rewards[:] = 1.0
        DeferredRolloutBuffer.install(buf)
        assert isinstance(buf, DeferredRolloutBuffer) and isinstance(buf, kind)
        calls = []
        buf.before_returns = lambda calls=calls: calls.append(1)
        buf.compute_returns_and_advantage(th.zeros(1), np.zeros(1))
        assert calls == [1] and (buf.rewards == 1.0).all()
        DeferredRolloutBuffer.install(buf)  # twice is once
        assert type(buf).__mro__.count(DeferredRolloutBuffer) == 1
    assert offline_llmrl.DeferredRolloutBuffer is DeferredRolloutBuffer
    assert offline_llmrl.DeferredLabels is DeferredLabels
    assert {"DeferredLabels", "DeferredRolloutBuffer"} <= set(offline_llmrl.__all__)


@pytest.mark.parametrize("sim", ["envpool", "highway-env"])
def test_make_env_passes_gymnasium_and_sb3_env_checks(sim):
    """``info`` is the same for the same seed and actions (gymnasium's check steps twice from one
    seed): no timing and no lifetime step count in it; both stay on the wrapper."""
    from gymnasium.utils.env_checker import check_env

    env = offline_llmrl.make_env(backend="rules", sim=sim, env_config={"duration": 4})
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # their advice on bounds and shapes, not failures
            # highway-env's spec lists SB3's Monitor, which gymnasium cannot remake from it
            check_env(env, skip_render_check=True, skip_close_check=sim == "highway-env")
            sb3_check_env(env, warn=False)
        t = env.t
        env.reset(seed=0)
        *_, info = env.step(1)
        assert env.t == t + 1
        assert not {"llm_step", "llm_latency_s"} & set(info)
        assert info["llm_best"] and env.last_latency_s is not None and env.last_latency_s >= 0
    finally:
        env.close()
