"""The amortized reward: the student learns its labeller, the budget holds, late labels land."""

from __future__ import annotations

import json
import random
import re

import pytest
from conftest import Counting, Gated, budget_labeller, cold_llama_config
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.callbacks import BaseCallback

from offline_llmrl.actions import ACTIONS
from offline_llmrl.backends.rules import RulesBackend
from offline_llmrl.config import RunError, TrainConfig
from offline_llmrl.decision import DecisionRequest
from offline_llmrl.probe import rollout_scenes
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.rewards import RewardError
from offline_llmrl.rewards.shaping import make_shaped_env
from offline_llmrl.rewards.student import (
    N_FEATURES,
    RewardStudent,
    available_mask,
    scene_features,
)
from offline_llmrl.training import DeferredLabels, DeferredRolloutBuffer

TEMPLATE = PromptTemplate.load("default")
DQN_TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 1000}
PPO_TINY = {"policy_kwargs": {"net_arch": [8]}, "n_steps": 48, "batch_size": 16, "n_epochs": 1}

pytestmark = pytest.mark.slow  # loads the bundled model or trains: the slow tier


def test_features_have_one_layout():
    scene, last = rollout_scenes(1)[0]
    x = scene_features(scene, last)
    assert x.shape == (N_FEATURES,) and x.dtype.name == "float32"
    assert list(available_mask(scene)) == [a in scene.available_actions for a in ACTIONS]


def test_the_student_learns_a_known_labeller():
    """Taught by the rules backend, it agrees with it on held-out states."""
    rules = RulesBackend()
    rows = []
    for scene, last in rollout_scenes(360):
        d = rules.decide(TEMPLATE.render(scene, last, "two"))
        rows.append((scene_features(scene, last), available_mask(scene), d.best, d.second))
    student = RewardStudent("rules-test", seed=0)
    for row in rows[:240]:
        student.add(*row)
    student.fit(steps=300)
    held = rows[240:]
    preds = [student.predict(x, m) for x, m, _, _ in held]
    agree = sum(p.best == b for p, (_, _, b, _) in zip(preds, held, strict=True)) / len(held)
    assert agree >= 0.9, agree
    for p, (_, m, _, _) in zip(preds, held, strict=True):
        assert m[ACTIONS.index(p.best)]  # never an unavailable action


def test_the_budget_is_never_exceeded_and_audits_are_scored_before_learning():
    env = make_shaped_env("highway-fast-v0", {"duration": 30}, Counting(), "combined", TEMPLATE)
    labeller = budget_labeller(env.backend, RewardStudent("t"), TEMPLATE, budget=0.1, audit=0.05)
    env.labeller = labeller
    env.reset(seed=0)
    rng = random.Random(1)
    for _ in range(400):
        _, _, term, trunc, info = env.step(rng.randrange(5))
        assert labeller.calls <= 0.1 * labeller.steps
        assert info["llm_source"] in ("llm", "student", "stand_in")
        if term or trunc:
            env.reset(seed=rng.randrange(1 << 20))
    env.close()
    st = labeller.summary()
    assert st["llm_calls"] == env.backend.calls and 0 < st["llm_share"] <= 0.1
    assert st["audits"] >= 5  # what they score: the next test
    assert st["student_labels"] == st["llm_calls"] - st["failed_calls"]
    # a student that is always unsure (cold: no guess at all) uses the whole budget: the audits
    # their share, the unsure states the rest (budget - audit share), not what is left of the
    # rest once the audits are subtracted again
    unsure = st["llm_calls"] - labeller.audit_calls
    assert labeller.audit_calls == st["audits"]
    assert unsure >= (0.1 - 0.05) * 400 - 2, (unsure, labeller.audit_calls)
    assert st["llm_share"] >= 0.1 - 3 / 400


def test_unsure_states_get_the_budget_less_the_audit_share():
    """--llm-budget 0.02 with audits at 0.01: the unsure states' calls are 0.01 of the steps
    (the bug gave them what the audits left of 0.01, about 0.0001) and all calls stay within
    0.02."""
    from offline_llmrl.probe import rollout_scenes

    backend = Counting()
    lab = budget_labeller(backend, RewardStudent("t"), TEMPLATE, budget=0.02, audit=0.01,
                            seed=3, min_labels=10**9)  # cold throughout: always unsure
    requests = [TEMPLATE.render(s, last) for s, last in rollout_scenes(50, seed=2)]
    for i in range(3000):
        lab.label(requests[i % len(requests)])
        lab.collect(block=True)
        assert lab.calls <= 0.02 * lab.steps
    lab.close()
    unsure = backend.calls - lab.audits
    assert lab.audits > 10  # about 30 audits drawn; each within the budget
    assert 0.0095 * 3000 <= unsure <= 0.01 * 3000, unsure
    assert backend.calls >= 0.02 * 3000 - 2


@pytest.mark.parametrize(("budget", "audit"), [(0.02, 0.02), (0.02, 0.05), (0.5, 1.0)])
def test_an_audit_share_at_or_above_the_budget_is_refused(budget, audit):
    with pytest.raises(RewardError, match=f"the audit share {audit} is at or above the LLM "
                       f"budget {budget}: no call would be left"):
        budget_labeller(Counting(), RewardStudent("t"), TEMPLATE, budget=budget, audit=audit)
    budget_labeller(Counting(), RewardStudent("t"), TEMPLATE, budget=0.02, audit=0.0).close()
    budget_labeller(Counting(), RewardStudent("t"), TEMPLATE, budget=1.0, audit=1.0).close()


def test_audit_agreement_is_the_share_of_audits_where_the_llm_gave_the_students_answer():
    """Every step audited: the agreement is the share of steps on which the student's answer
    for the state, before it learns the label, is the one the LLM gives. During the cold start
    the stand-in (the rules twin, here the LLM itself) is paid, but the audit scores the
    student's own guess: the stand-in agreeing with the LLM says nothing of the student."""
    env = make_shaped_env("highway-fast-v0", {"duration": 30}, Counting(), "combined", TEMPLATE)
    labeller = budget_labeller(env.backend, RewardStudent("t"), TEMPLATE, budget=1.0, audit=1.0)
    env.labeller = labeller
    llm, label, paid, warm = RulesBackend(), labeller.label, [], []

    def recorded(request):
        x, mask = labeller._features(request)
        guess = labeller.student.predict(x, mask).best  # what the student says before it learns
        warm.append(labeller.student.labels >= labeller.min_labels)
        out = label(request)
        paid.append(guess == llm.decide(request).best)
        return out

    labeller.label = recorded
    env.reset(seed=0)
    rng = random.Random(1)
    for _ in range(150):
        *_, term, trunc, _ = env.step(rng.randrange(5))
        if term or trunc:
            env.reset(seed=rng.randrange(1 << 20))
    env.close()
    st = labeller.summary()
    assert st["audits"] == st["llm_calls"] == len(paid) == 150
    assert 0 < sum(paid) < len(paid)  # the student's guesses are not all right yet
    assert st["audit_agreement"] == pytest.approx(sum(paid) / len(paid))
    # the same over the audits asked once the student had its labels: the cold start's
    # untrained guesses left out
    after = [p for p, w in zip(paid, warm, strict=True) if w]
    assert 0 < len(after) < len(paid) and st["warm_audits"] == len(after)
    assert st["warm_audit_agreement"] == pytest.approx(sum(after) / len(after))


def _slow_env():
    env = make_shaped_env("highway-fast-v0", {"duration": 20}, Gated(), "combined", TEMPLATE)
    env.labeller = budget_labeller(env.backend, RewardStudent("t"), TEMPLATE, budget=0.3,
                                     audit=0.05)
    return env.backend.watch(env)


class _Watch(BaseCallback):
    """Records each correction with the buffer position it was meant for, and (PPO) what is
    still out when SB3 is about to compute the rollout's returns."""

    def __init__(self, deferred: DeferredLabels) -> None:
        super().__init__()
        self.deferred, self.log, self.at_returns = deferred, [], []

    def _init_callback(self) -> None:
        env, deferred = self.deferred.envs[0], self.deferred
        take = env.take_corrections

        def logged():
            out = take()
            buf = getattr(self.model, "replay_buffer", None)
            for t, r in out:
                pos = deferred.where.get((0, t))
                before = None if buf is None or pos is None else float(buf.rewards[pos, 0])
                self.log.append((t, pos, before, r))
            return out

        env.take_corrections = logged
        buffer = getattr(self.model, "rollout_buffer", None)
        if isinstance(buffer, DeferredRolloutBuffer):
            hook = buffer.before_returns

            def checked():
                hook()
                self.at_returns.append((len(env.labeller._pending), len(env._open),
                                        len(env.corrections)))

            buffer.before_returns = checked

    def _on_step(self) -> bool:
        return True


def test_a_deferred_label_reaches_the_replay_buffer():
    env = _slow_env()
    model = DQN("MlpPolicy", env, seed=0, verbose=0, **DQN_TINY)
    deferred = DeferredLabels([env])
    watch = _Watch(deferred)
    model.learn(150, callback=[deferred, watch])
    env.close()
    assert deferred.applied > 0 and len(watch.log) == deferred.applied + deferred.expired
    buf = model.replay_buffer
    for _step, pos, before, delta in watch.log:  # added to what was stored, never put in place
        assert pos is not None and buf.rewards[pos, 0] == pytest.approx(before + delta)


def test_ppo_rewards_are_final_before_its_advantages():
    env = _slow_env()
    model = PPO("MlpPolicy", env, seed=0, verbose=0, rollout_buffer_class=DeferredRolloutBuffer,
                **PPO_TINY)
    deferred = DeferredLabels([env])
    watch = _Watch(deferred)
    model.learn(96, callback=[deferred, watch])
    env.close()
    # two rollouts; when SB3 computes each one's returns, no answer of it is still out
    assert watch.at_returns == [(0, 0, 0), (0, 0, 0)]
    assert deferred.applied > 0 and deferred.expired == 0


@pytest.mark.parametrize(("llm", "message"), [
    ({"budget": 0.0}, "--llm-budget is a share of steps in (0, 1]"),
    ({"budget": 1.5}, "--llm-budget is a share of steps in (0, 1]"),
    ({"warmup_labels": -1}, "--warmup-labels must be a whole number >= 0"),
    ({"student": "/nonexistent"}, "no reward_student.pt there"),
])
def test_bad_amortized_settings(llm, message):
    cfg = TrainConfig.from_dict({"llm": {"backend": "llama", **llm}})
    with pytest.raises(RunError, match=re.escape(message)):
        cfg.validate()


def test_the_default_is_amortized_for_model_backends_only():
    spec = TrainConfig().reward.spec
    assert TrainConfig.from_dict({"llm": {"backend": "llama"}}).llm.amortized(spec)
    assert not TrainConfig.from_dict({"llm": {"backend": "llama", "budget": 1.0}}).llm.amortized(spec)
    assert not TrainConfig.from_dict({"llm": {"backend": "rules"}}).llm.amortized(spec)
    # a folder written before the student asked the LLM every step, and still does
    assert TrainConfig.from_dict({"backend": "llama", "reward": "combined"}).llm.share == 1.0


def test_a_student_of_another_prompt_is_refused(tmp_path):
    student = RewardStudent("llama:m:default:paper:abc:one")
    scene, last = rollout_scenes(1)[0]
    student.add(scene_features(scene, last), available_mask(scene), "IDLE", None)
    student.save(tmp_path / "s.pt")
    again = RewardStudent.load(tmp_path / "s.pt", "llama:m:default:paper:abc:one")
    assert again.labels == 1 and again.best == student.best
    with pytest.raises(RewardError, match="learned 'llama:m:default:paper:abc:one'"):
        RewardStudent.load(tmp_path / "s.pt", "llama:m:conservative:paper:def:one")


@pytest.mark.llama
def test_amortized_llama_run_resumes_its_student(tmp_path, monkeypatch):
    """A real run on the bundled model: the student is saved, reported, and continued."""
    from offline_llmrl.training import train

    cfg = cold_llama_config(tmp_path, monkeypatch, DQN_TINY)
    run = tmp_path / "run"
    summary = train(cfg, run, argv=["test"])
    st = summary["reward_student"]
    assert (run / "reward_student.pt").is_file()
    assert 0 < st["llm_calls"] <= 0.2 * 120
    assert sum(st[f"from_{s}"] for s in ("llm", "cache", "student", "stand_in", "none")) == 120
    # fewer labels than the student needs: paid the rules twin, never the untrained guess
    assert st["student_labels"] < 32 and st["from_student"] == 0 and st["from_stand_in"] > 0
    assert st["started_from"] == "fresh"  # llm.student: fresh, though one is shipped
    labels = st["student_labels"]
    rows = (run / "episodes.csv").read_text().splitlines()
    assert "from_student" in rows[0] and "from_stand_in" in rows[0]

    cfg.timesteps = 60
    again = train(cfg, run, resume=True, argv=["test", "--resume"])
    assert again["timesteps"] == 180
    ast = again["reward_student"]
    assert ast["started_from"] == str(run / "reward_student.pt")  # its own, not a fresh one
    assert ast["student_labels"] >= labels
    # the bookkeeping goes on from the first segment: the budget's steps, calls, sources
    assert ast["steps"] == 180 and ast["llm_calls"] >= st["llm_calls"]
    assert sum(ast[f"from_{s}"] for s in ("llm", "cache", "student", "stand_in", "none")) == 180
    saved = json.loads((run / "summary.json").read_text())
    assert saved["reward_student"]["student_labels"] == ast["student_labels"]


def test_warm_up_labels_states_before_training():
    backend = Counting()
    labeller = budget_labeller(backend, RewardStudent("t"), TEMPLATE)
    requests = [TEMPLATE.render(s, last) for s, last in rollout_scenes(40)]
    labeller.warm_up(requests)
    assert labeller.student.labels == 40 == backend.calls == labeller.warmup["calls"]
    # fitted on four fifths, scored on the fifth held out, then fitted on all of them
    assert labeller.student.updates == 250
    assert labeller.warmup["held_out"] == 8 and labeller.warmup["labels"] == 40
    assert labeller.steps == labeller.calls == 0  # the budget counts training steps only


def test_a_lookahead_prompts_student_reads_each_actions_projection():
    """The look-ahead scene's marks are in its student's features: each action's projected
    level, after the compact layout, which stays as it was."""
    from offline_llmrl.projection import LEVELS, rank_projections
    from offline_llmrl.rewards.student import (
        N_LOOKAHEAD,
        N_ROUTE,
        PER_ACTION,
        feature_spec,
        n_features,
    )

    look = PromptTemplate.load("adapter-lookahead-default")
    assert n_features(look) == N_FEATURES + N_LOOKAHEAD + N_ROUTE
    assert n_features(TEMPLATE) == N_FEATURES
    for scene, last in rollout_scenes(40, seed=2):
        x = scene_features(scene, last, *feature_spec(look))
        assert x.shape == (N_FEATURES + N_LOOKAHEAD + N_ROUTE,)
        assert not x[N_FEATURES + N_LOOKAHEAD:].any()  # the highway has no goal
        assert list(x[:N_FEATURES]) == list(scene_features(scene, last, look.headways))
        levels = {p.action: p.level for p in rank_projections(scene, look.horizon)}
        for i, a in enumerate(ACTIONS):
            block = x[N_FEATURES + i * PER_ACTION:N_FEATURES + (i + 1) * PER_ACTION]
            if a in levels:
                assert list(block[:len(LEVELS)]).index(1.0) == levels[a]
            else:
                assert not block.any()
    # a student of the compact layout is refused by a look-ahead labeller, and the other way
    with pytest.raises(RewardError, match=f"reads {N_FEATURES} features"):
        budget_labeller(RulesBackend(), RewardStudent("t"), look)
    lab = budget_labeller(RulesBackend(), RewardStudent("t", n_features=n_features(look)), look)
    lab.close()
    # a route-blind look-ahead student (the layout fitted before the route block) still
    # answers, on the features before the block
    blind = RewardStudent("t", n_features=N_FEATURES + N_LOOKAHEAD)
    lab = budget_labeller(RulesBackend(), blind, look)
    scene, last = rollout_scenes(1, seed=2)[0]
    x, _ = lab._features(DecisionRequest([], scene, last_action=last))
    assert x.shape == (N_FEATURES + N_LOOKAHEAD,)
    lab.close()


def _late_fix_in_shaping() -> bool:
    """Whether ``LLMRewardWrapper._correct`` counts a late answer for a step paid no LLM term
    as asked (the fix this test waits for lives in rewards/shaping.py)."""
    import inspect

    from offline_llmrl.rewards.shaping import LLMRewardWrapper

    return "o.guess is None" in inspect.getsource(LLMRewardWrapper._correct)


@pytest.mark.xfail(not _late_fix_in_shaping(), strict=True,
                   reason="rewards/shaping.py _correct: a late answer for a cold step must count "
                          "as asked")
def test_cold_start_none_late_answers_keep_agreement_a_share():
    """--cold-start none: a cold step is paid no LLM term, so it is not asked; when its answer
    comes late, the step is paid it, and it counts as asked: agree never exceeds asked, and
    llm_agreement stays a share."""
    env = make_shaped_env("highway-fast-v0", {"duration": 8}, Gated(), "combined", TEMPLATE)
    env.labeller = budget_labeller(env.backend, RewardStudent("t"), TEMPLATE, budget=0.5,
                                     audit=0.0, stand_in="none", min_labels=10**9)
    env = env.backend.watch(env)
    inner = env
    episodes = []
    env.reset(seed=0)
    episodes.append(inner.stats)
    rng = random.Random(0)
    for _ in range(40):
        *_, term, trunc, _ = env.step(rng.randrange(5))
        if term or trunc:
            env.reset(seed=rng.randrange(1 << 20))
            episodes.append(inner.stats)
    rows = inner.finish()
    env.close()
    late = sum(st.sources["llm"] for st in episodes)
    assert late > 0, "no late answer: the backend was not slow enough"
    for st in episodes:
        assert st.agree <= st.asked, (st.agree, st.asked)
        assert st.asked == st.sources["llm"]  # every step paid an LLM term, none before
    for r in rows:
        assert 0.0 <= r["llm_agreement"] <= 1.0
