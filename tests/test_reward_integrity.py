"""Rewards that are what they claim: what SB3 stores, what the logs report, what a resume counts.

Each test here failed on the code before its fix: a late answer written over PPO's time-limit
bootstrap, a proxy verdict lost in the step its own episode ended, a resume that restarted the
reward student's counters, an untrained student's guess paid as reward, episode rows that showed
the guesses instead of what was finally paid, and bad hyperparameter values that trained.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time

import numpy as np
import pytest
import torch
from conftest import Counting, Gated, budget_labeller, cold_llama_config
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.callbacks import BaseCallback

from offline_llmrl.backends.rules import RulesBackend
from offline_llmrl.cli import main
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.rewards.judges import Verdict
from offline_llmrl.rewards.objectives import Objective
from offline_llmrl.rewards.proxy import make_proxy_env
from offline_llmrl.rewards.shaping import make_shaped_env
from offline_llmrl.rewards.step import step_reward
from offline_llmrl.rewards.student import RewardStudent
from offline_llmrl.training import DeferredLabels, DeferredRolloutBuffer

TEMPLATE = PromptTemplate.load("default")
DQN_TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 2000}


def _late_env(duration: int, invalid: bool = False, budget: float = 0.5):
    """Every LLM answer is held until its step has returned (``conftest.Gated``), so each one
    comes late however fast or busy the machine is."""
    env = make_shaped_env("highway-fast-v0", {"duration": duration}, Gated(invalid),
                          "combined", TEMPLATE)
    # min_labels 0: the student answers from the first step, so every LLM answer is a late one
    env.labeller = budget_labeller(env.backend, RewardStudent("t"), TEMPLATE, budget=budget,
                                     audit=0.05, min_labels=0, confidence=1.01)
    return env.backend.watch(env)


class Steps(BaseCallback):
    """Each step's id, buffer position, what was returned, and the episode rows written."""

    def __init__(self, deferred: DeferredLabels) -> None:
        super().__init__()
        self.deferred = deferred
        self.steps: list[dict] = []
        self.rows: list[dict] = []
        self.deltas: dict[int, float] = {}
        self.rollout_checks: list[tuple[int, int]] = []

    def _init_callback(self) -> None:
        env = self.deferred.envs[0]
        take = env.take_corrections

        def logged():
            out = take()
            for t, d in out:
                self.deltas[t] = self.deltas.get(t, 0.0) + d
            return out

        env.take_corrections = logged
        buffer = getattr(self.model, "rollout_buffer", None)
        if isinstance(buffer, DeferredRolloutBuffer):
            hook = buffer.before_returns

            def check():
                hook()  # every answer of the rollout is in: compare with what SB3 stored
                self.rollout_checks.append(self._check_rollout())

            buffer.before_returns = check

    def _check_rollout(self) -> tuple[int, int]:
        """(truncated steps corrected late, of which SB3's bootstrap survived)."""
        buf, gamma = self.model.rollout_buffer, self.model.gamma
        late = kept = 0
        for s in self.steps[-buf.buffer_size:]:
            final = s["paid"] + self.deltas.get(s["t"], 0.0)
            stored = float(buf.rewards[s["pos"], 0])
            if s["terminal"] is None:
                assert stored == pytest.approx(final, abs=1e-5)
                continue
            with torch.no_grad():
                obs = self.model.policy.obs_to_tensor(s["terminal"])[0]
                v = float(self.model.policy.predict_values(obs)[0])
            if s["t"] in self.deltas:
                late += 1
                kept += stored == pytest.approx(final + gamma * v, abs=1e-4)
        return late, kept

    def _on_step(self) -> bool:
        buffer = getattr(self.model, "replay_buffer", None) or self.model.rollout_buffer
        for env, info, done in zip(self.deferred.envs, self.locals["infos"], self.locals["dones"],
                                   strict=True):
            truncated = done and info.get("TimeLimit.truncated", False)
            self.steps.append({"t": env.t, "pos": buffer.pos,
                               "paid": info["shaped_reward"], "done": bool(done),
                               "terminal": info.get("terminal_observation") if truncated else None})
            self.rows += info.get("late_episode_stats", [])
            if "episode_stats" in info:
                self.rows.append(info["episode_stats"])
        return True


def _dqn(env, timesteps: int, seed: int = 0) -> tuple[DQN, DeferredLabels, Steps]:
    """A tiny DQN on ``env`` with the deferred rewards; the answers still out at the end are
    collected and their rows recorded, as ``train`` does."""
    model = DQN("MlpPolicy", env, seed=seed, verbose=0, **DQN_TINY)
    deferred = DeferredLabels([env])
    steps = Steps(deferred)
    model.learn(timesteps, callback=[deferred, steps])
    steps.rows += deferred.finish()
    env.close()
    return model, deferred, steps


@pytest.mark.slow
def test_ppo_keeps_the_time_limit_bootstrap_under_late_answers():
    """SB3 stores r + gamma * V(s_T) at a truncated step; a late answer adds, never overwrites."""
    env = _late_env(duration=8)
    model = PPO("MlpPolicy", env, seed=0, verbose=0, rollout_buffer_class=DeferredRolloutBuffer,
                n_steps=128, batch_size=32, n_epochs=1, policy_kwargs={"net_arch": [8]})
    deferred = DeferredLabels([env])
    steps = Steps(deferred)
    model.learn(256, callback=[deferred, steps])
    env.close()
    late = sum(n for n, _ in steps.rollout_checks)
    kept = sum(k for _, k in steps.rollout_checks)
    assert late >= 3, steps.rollout_checks  # truncated steps whose answer came after them
    assert kept == late, steps.rollout_checks


@pytest.mark.slow
def test_dqn_stores_the_finally_paid_reward_and_the_rows_show_it():
    """Every corrected transition holds the paid reward plus its correction; each episode row's
    length and shaped return are those of its stored transitions; every LLM call lands in one
    count."""
    env = _late_env(duration=10)
    model, deferred, steps = _dqn(env, 200, seed=0)
    buf = model.replay_buffer
    assert steps.deltas, "no answer came late: the backend was not slow enough"
    for s in steps.steps:
        assert buf.rewards[s["pos"], 0] == pytest.approx(s["paid"] + steps.deltas.get(s["t"], 0.0),
                                                         abs=1e-5)
    episodes, current = [], []
    for s in steps.steps:
        current.append(float(buf.rewards[s["pos"], 0]))
        if s["done"]:
            episodes.append(current)
            current = []
    assert len(steps.rows) == len(episodes) > 3
    stored = sorted((len(e), round(sum(e), 4)) for e in episodes)
    shown = sorted((r["length"], round(r["shaped_return"], 4)) for r in steps.rows)
    assert shown == stored
    lab = env.labeller
    counts = deferred.counters()
    assert lab.calls == lab.answered_in_time + counts["deferred_applied"] + \
        counts["deferred_expired"] + counts["deferred_unused"]
    assert counts["deferred_applied"] > 0


@pytest.mark.slow
def test_an_invalid_late_answer_is_paid_by_the_same_policy_as_one_in_time():
    """The backend's on_error answer (here the rules fallback, flagged invalid) is paid late too,
    and counted as invalid in the episode's row."""
    env = _late_env(duration=10, invalid=True)
    model, deferred, steps = _dqn(env, 150, seed=0)
    assert deferred.applied > 0 and steps.deltas
    invalid = sum(r["llm_invalid"] for r in steps.rows)  # rows of the finished episodes
    assert 0 < invalid <= deferred.applied + env.labeller.answered_in_time
    lab = env.labeller
    counts = deferred.counters()
    assert lab.calls == lab.answered_in_time + sum(counts.values())


class Flaky:
    """Yes to every episode without a collision; slow on every 4th call, instant otherwise."""

    name = "flaky"

    def __init__(self) -> None:
        self.calls = self.yes = 0
        self.lock = threading.Lock()

    def judge(self, episode, messages) -> Verdict:
        with self.lock:
            self.calls += 1
            slow = self.calls % 4 == 0
        if slow:
            time.sleep(0.3)
        yes = not any(f.crashed for f in episode.facts)
        with self.lock:
            self.yes += yes
        return Verdict(yes=yes, raw="Yes" if yes else "No", judge=self.name)


@pytest.mark.slow
def test_a_verdict_given_in_the_step_its_episode_ends_reaches_the_buffer():
    objective = Objective.load("conservative")
    judge = Flaky()
    env = make_proxy_env("highway-fast-v0", {"duration": 3}, judge, objective, judge_worker=True)
    model, deferred, steps = _dqn(env, 200, seed=0)
    buf = model.replay_buffer
    assert judge.yes > 20
    # the proxy reward alone (w_env 0): the stored rewards add up to the Yes verdicts
    n = len(steps.steps)
    assert float(buf.rewards[:n, 0].sum()) == pytest.approx(judge.yes)
    assert deferred.counters()["deferred_expired"] == 0
    episodes = sum(s["done"] for s in steps.steps)
    lengths = []
    run = 0
    for s in steps.steps:
        run += 1
        if s["done"]:
            lengths.append(run)
            run = 0
    assert sorted(r["length"] for r in steps.rows) == sorted(lengths)
    assert len(steps.rows) == episodes
    assert sum(r["proxy_verdict"] for r in steps.rows) == judge.yes


@pytest.mark.slow
def test_an_untrained_student_is_never_paid():
    """Until the student has min_labels labels, the step is paid the prompt's rules twin (or no
    LLM term at all), not the student's guess."""
    from offline_llmrl.probe import rollout_scenes

    requests = [TEMPLATE.render(s, last) for s, last in rollout_scenes(60, seed=4)]
    rules = RulesBackend()
    lab = budget_labeller(Counting(), RewardStudent("t"), TEMPLATE, budget=0.01, audit=0.0)
    labels = [lab.label(r) for r in requests]
    assert {lb.source for lb in labels} == {"stand_in"}
    assert [lb.decision.best for lb in labels] == [rules.decide(r).best for r in requests]
    lab.close()
    none = budget_labeller(Counting(), RewardStudent("t"), TEMPLATE, budget=0.01, audit=0.0,
                             stand_in="none")
    lb = none.label(requests[0])
    assert lb.decision is None and lb.source == "none"
    shaped, llm = step_reward("combined", "IDLE", lb.decision, 0.7, 25.0, False)
    assert (shaped, llm) == (0.7, None)  # the env reward, no LLM term
    none.close()


@pytest.mark.slow
def test_a_trained_student_answers_and_its_guess_is_paid():
    from offline_llmrl.probe import rollout_scenes

    lab = budget_labeller(Counting(), RewardStudent("t"), TEMPLATE, budget=1.0, audit=0.0,
                            min_labels=8, confidence=0.0)
    pairs = rollout_scenes(40, seed=5)
    lab.warm_up([TEMPLATE.render(s, last) for s, last in pairs[:20]])
    label = lab.label(TEMPLATE.render(*pairs[30]))
    assert label.source == "student" and label.decision.extra["source"] == "student"
    lab.close()


BAD_HYPERPARAMS = [
    ("gamma: 2.0", "gamma=2.0 is not allowed; gamma must be a number at least 0 and at most 1"),
    ("batch_size: 0", "batch_size=0 is not allowed; batch_size must be a whole number at least 1"),
    ("buffer_size: big", "buffer_size='big' is not allowed"),
    ("policy_kwargs: {net_arch: [a, b]}", "policy_kwargs.net_arch=['a', 'b'] is not allowed"),
    ("learning_rate: -1", "learning_rate=-1 is not allowed"),
    ("exploration_final_eps: 1.5", "exploration_final_eps=1.5 is not allowed"),
]
BAD_CONFIGS = [
    ("vehicles_count: -5", "vehicles_count=-5 is not allowed"),
    ("duration: 0", "duration=0 is not allowed"),
    ("lanes_count: 2.5", "lanes_count=2.5 is not allowed"),
    ("duration: 1e3", "YAML reads a number without a dot (1e9) as a string"),
    ("reward_speed_range: [30, 20]", "reward_speed_range=[30, 20] is not allowed"),
]


@pytest.mark.parametrize(("flag", "text", "message"),
                         [("--hyperparams", t, m) for t, m in BAD_HYPERPARAMS]
                         + [("--env-config", t, m) for t, m in BAD_CONFIGS])
@pytest.mark.slow
def test_bad_values_are_refused_before_the_run_folder_exists(tmp_path, monkeypatch, capsys,
                                                             flag, text, message):
    f = tmp_path / "in.yml"
    f.write_text(text + "\n")
    out = tmp_path / "run"
    monkeypatch.setattr(sys, "argv", ["offline-llmrl", "train", "--backend", "rules",
                                      "--timesteps", "50", flag, str(f), "--out", str(out),
                                      "--no-progress"])
    with pytest.raises(SystemExit) as exit_:
        main()
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert message in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_yaml_numbers_without_a_dot_are_taken_as_numbers():
    from offline_llmrl.hyperparams import check_hyperparams

    hp = check_hyperparams({"buffer_size": "1e5", "learning_rate": "5e-4", "gamma": 0.9})
    assert hp == {"buffer_size": 100000, "learning_rate": 5e-4, "gamma": 0.9}
    assert isinstance(hp["buffer_size"], int)
    assert math.isclose(hp["learning_rate"], 5e-4)
    assert np.isfinite(hp["gamma"])
    assert json.dumps(hp)


@pytest.mark.llama
@pytest.mark.slow
def test_a_killed_amortized_run_resumes_its_student_and_counters_from_the_checkpoint(tmp_path,
                                                                                   monkeypatch):
    """Killed with kill -9 (no model.zip, no student saved at the end): the checkpoint holds the
    student and its counters, so the resumed run's budget and summary count the whole run."""
    from offline_llmrl.training import train

    cfg = cold_llama_config(tmp_path, monkeypatch, DQN_TINY, checkpoint_every=50)
    run = tmp_path / "run"
    train(cfg, run, argv=["test"])
    ck = run / "checkpoints"
    assert (ck / "reward_student_100_steps.pt").is_file()
    saved = json.loads((ck / "reward_student_100_steps.json").read_text())
    assert saved["steps"] == 100 and saved["calls"] > 0
    for name in ("model.zip", "reward_student.pt", "reward_student.json", "replay_buffer.pkl",
                 "summary.json"):  # what a kill -9 before the end would not have written
        (run / name).unlink()
    cfg.timesteps = 60
    again = train(cfg, run, resume=True, argv=["test", "--resume"])
    st = again["reward_student"]
    assert again["timesteps"] == 160
    assert st["steps"] == 160 and st["llm_calls"] >= saved["calls"]
    checkpointed = torch.load(ck / "reward_student_100_steps.pt", weights_only=False)
    assert st["student_labels"] >= len(checkpointed["best"]) > 0
