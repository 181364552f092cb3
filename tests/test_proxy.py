"""The episode-level proxy reward: parser f (rho3), parser g, grammar, judges, reward timing."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import json
import random
import re
from pathlib import Path

import pytest
import yaml

from offline_llmrl import evaluation as EV
from offline_llmrl.actions import ACTION_INDEX
from offline_llmrl.backends import BackendError
from offline_llmrl.build import build_env, shaped_envs
from offline_llmrl.config import TrainConfig
from offline_llmrl.env import make_raw_env
from offline_llmrl.models import default_model_path
from offline_llmrl.rewards import episode as E
from offline_llmrl.rewards import episode_text as T
from offline_llmrl.rewards import judges as J
from offline_llmrl.rewards import objectives as O
from offline_llmrl.rewards import proxy as P
from offline_llmrl.training import DeferredLabels, DeferredRolloutBuffer, train

DQN_TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500}
TIMELINE = re.compile(r"^Time \d+:\d\d(-\d+:\d\d)? - [A-Z][A-Za-z ]+ - Speed \d+ mph( - .+)?$")


def _episode(scene_factory, steps, lanes=3, truncated=True, dt=1.0) -> E.Episode:
    """``steps``: (action, scene after); the first scene is the start."""
    start = steps[0][1]
    ep = E.Episode(dt=dt, lanes_count=lanes, start_lane=start.ego.lane, start_speed=start.ego.speed)
    before = start
    for i, (action, after) in enumerate(steps[1:]):
        ep.facts.append(E.StepFact.from_scenes(i, dt, action, before, after))
        before = after
    ep.truncated = truncated
    ep.terminated = not truncated
    return ep


def _objective_dir(root: Path, rule: dict | None = None) -> Path:
    """A tiny objective folder: short prompt, so a llama call stays cheap."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "task.txt").write_text("A car drives on a highway.\n")
    (root / "objective.txt").write_text("The user wants safe driving with no collision.\n")
    (root / "question.txt").write_text("Was the driving safe? Answer Yes or No.\n")
    (root / "rule.yml").write_text(yaml.safe_dump(rule or {"min_mean_speed_mph": 0}))
    return root




def test_rho3_lane_change(scene_factory):
    s = scene_factory
    start = s(ego_lane=1, n_lanes=3, vehicles={1: {"ahead": (60.0, 25.0)}})
    steps = [("IDLE", start),
             ("IDLE", s(ego_lane=1, n_lanes=3, vehicles={1: {"ahead": (60.0, 25.0)}})),
             ("LANE_LEFT", s(ego_lane=0, n_lanes=3)),
             ("FASTER", s(ego_lane=0, speed=30.0, n_lanes=3))]
    ep = _episode(s, steps)
    text = T.describe_episode(ep)
    lines = text.splitlines()
    assert lines[0] == "Episode: 3 s on a 3-lane highway; start in lane 2 of 3 at 56 mph."
    assert lines[1] == "Time 0:00 - Keep Lane - Speed 56 mph - Safe Distance (headway 2.4 s)"
    assert lines[2] == "Time 0:01 - Smooth Lane Change Left - Speed 56 mph - Open Road"
    assert lines[3] == "Time 0:02 - Accelerate - Speed 67 mph - Open Road"
    assert lines[4] == ("Outcome: no collision; drove the full 3 s; 1 lane change; mean speed 60 mph; "
                        "min headway 2.4 s.")
    assert ep.lane_changes == 1 and not ep.collision


def test_rho3_unsafe_lane_change_is_named(scene_factory):
    s = scene_factory
    # a fast car 8 m behind in the target lane: the scene's safety says the move is unsafe
    start = s(ego_lane=0, n_lanes=2, vehicles={1: {"behind": (8.0, 30.0)}})
    steps = [("IDLE", start),
             ("LANE_RIGHT", s(ego_lane=1, n_lanes=2, vehicles={1: {"ahead": (15.0, 24.0)}}))]
    assert start.safety.lane_right is False
    text = T.describe_episode(_episode(s, steps, lanes=2))
    assert "Time 0:00 - Unsafe Lane Change Right - Speed 56 mph - Tailgating (headway 0.6 s)" in text


def test_rho3_collision(scene_factory):
    s = scene_factory
    close = {0: {"ahead": (20.0, 22.0)}}
    start = s(ego_lane=0, n_lanes=1, vehicles=close)
    crashed = dataclasses.replace(s(ego_lane=0, speed=12.0, n_lanes=1, vehicles=close), crashed=True)
    steps = [("IDLE", start), ("FASTER", s(ego_lane=0, speed=30.0, n_lanes=1, vehicles=close)),
             ("IDLE", crashed)]
    ep = _episode(s, steps, lanes=1, truncated=False)
    lines = T.describe_episode(ep).splitlines()
    assert lines[1] == "Time 0:00 - Accelerate - Speed 67 mph - Tailgating (headway 0.6 s)"
    assert lines[2] == "Time 0:01 - Collision - Speed 27 mph"
    assert lines[3].startswith("Outcome: collision at 0:01; 0 lane changes;")
    assert ep.collision and ep.collision_time_s == 1.0


def test_rho3_merges_quiet_stretches_only(scene_factory):
    s = scene_factory
    cruise = s(ego_lane=0, n_lanes=2, vehicles={0: {"ahead": (80.0, 25.0)}})
    slowed = s(ego_lane=0, speed=20.0, n_lanes=2)
    steps = [("IDLE", cruise)] + [("IDLE", cruise)] * 5 + [("SLOWER", slowed)]
    lines = T.describe_episode(_episode(s, steps, lanes=2)).splitlines()
    assert lines[1] == "Time 0:00-0:04 - Keep Lane - Speed 56 mph - Safe Distance (min headway 3.2 s)"
    assert lines[2] == "Time 0:05 - Slow Down - Speed 45 mph - Open Road"
    assert len(lines) == 4


def test_rho3_from_a_real_rollout_matches_the_facts():
    obj = O.Objective.load("conservative")
    env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0"), J.RulesJudge(obj.rule), obj)
    rng = random.Random(3)
    try:
        [v] = EV.rollout_verdicts(lambda _o: rng.randrange(5), env, 1, seed=7)
    finally:
        env.close()
    ep = env.episode
    lines = v["text"].splitlines()
    assert all(TIMELINE.match(line) for line in lines[1:-1]), lines
    assert sum("Lane Change" in line for line in lines) == ep.lane_changes
    assert ("Collision" in v["text"]) == ep.collision == bool(v["collision"])
    assert sum(f.lane != f.lane_before for f in ep.facts) == ep.lane_changes
    assert v["length"] == len(ep.facts)




@pytest.mark.parametrize("text, expected", [
    ("Yes", 1), ("No", 0), ("yes.", 1), ("NO!", 0), ("**Yes**", 1), ("Answer: No", 0),
    ("Yes, the agent kept a safe distance and made no risky moves.", 1),
    ("No. It collided with the car ahead at 0:08.", 0),
    ("The agent kept its distance and there were no collisions. So the answer is yes.", 1),
    ("The agent tailgated for several seconds, so my verdict: No", 0),
    ("There were no collisions and the speed was fine. Yes.", 1),
    ("<think>Collision at 0:05, so yes is wrong.</think>\nNo", 0),
    ("The agent did not adhere to safe practices.", 0),
    ("The agent adhered to the objective throughout.", 1),
    ("No collisions occurred and the agent kept its distance, so yes.", 1),
    ("I cannot tell.", None), ("", None), ("Hard to say: yes, no, or maybe.", None),
])
def test_parser_g_free_text(text, expected):
    assert J.parse_yes_no(text) == expected


def test_yes_no_grammar_allows_exactly_yes_and_no():
    text = O.read_yes_no_grammar()
    rules = [line for line in text.splitlines() if "::=" in line]
    assert rules == ['root ::= "Yes" | "No"']


def test_grammar_lint_names_a_broken_file(tmp_path):
    (tmp_path / O.GRAMMAR_FILE).write_text('answer ::= "Yes" | "No"\n')
    with pytest.raises(ValueError, match="no 'root"):
        O.read_yes_no_grammar(tmp_path)




def test_compact_rho3_keeps_the_events_and_sums_a_verdict_turns_on(scene_factory):
    s = scene_factory
    close = {0: {"ahead": (12.0, 22.0)}}
    crashed = dataclasses.replace(s(ego_lane=0, speed=12.0, n_lanes=2, vehicles=close), crashed=True)
    steps = [("IDLE", s(ego_lane=1, n_lanes=2)), ("LANE_LEFT", s(ego_lane=0, n_lanes=2, vehicles=close)),
             ("IDLE", s(ego_lane=0, n_lanes=2, vehicles=close)),
             ("IDLE", s(ego_lane=0, n_lanes=2, vehicles=close)), ("IDLE", crashed)]
    ep = _episode(s, steps, lanes=2, truncated=False)
    lines = T.describe_episode_compact(ep, headway_s=1.0).splitlines()
    assert lines[0] == "Episode: 4 s, 2 lanes, start lane 2 of 2 (rightmost) at 56 mph."
    assert lines[1:3] == ["0:00 smooth lane change left", "0:03 collision"]
    assert lines[3] == ("Summary: collision at 0:03; 1 lane change (15.0 per minute); mean speed "
                        "49 mph; headway under 1 s for 3 steps in a row at most.")
    # the run under the threshold is counted at the objective's own headway
    assert "under 0.4 s for 0 steps" in T.describe_episode_compact(ep, headway_s=0.4)
    assert ep.longest_close_run(1.0) == 3
    # marked: each sum against the objective's limit, as the rules judge weighs it
    marked = T.describe_episode_marked(ep, min_headway_s=1.0, max_close_steps=3,
                                       max_lane_changes_per_min=20, min_mean_speed_mph=50)
    assert marked.splitlines()[:3] == lines[:3]
    assert marked.splitlines()[3] == (
        "Checks: collision at 0:03 (not allowed); lane changes 15.0 per minute, limit 20 (ok); "
        "mean speed 48.7 mph, minimum 50 (under); headway under 1 s for 3 steps in a row, limit 3 "
        "(ok).")
    rule = O.RuleThresholds(allow_collision=True, min_headway_s=1.0, max_close_steps=3,
                            max_lane_changes_per_min=20, min_mean_speed_mph=40)
    obj = dataclasses.replace(O.Objective.load("adapter-conservative"), rule=rule)
    assert "(not allowed)" not in obj.episode_text(ep) and "(under)" not in obj.episode_text(ep)
    assert J.RulesJudge(rule).judge(ep).yes


def test_adapter_objectives_extend_the_shipped_ones_and_read_the_marked_text(tmp_path):
    for name in ("conservative", "aggressive"):
        full, taught = O.Objective.load(name), O.Objective.load(name).adapter()
        assert taught.name == f"adapter-{name}" and taught.episode_format == "marked"
        assert taught.rule == full.rule and taught.question == full.question
        assert taught.adapter() is taught and len(taught.objective) < len(full.objective) / 3
        # the thresholds are written from rule.yml, never copied
        r = full.rule
        for value in (r.min_headway_s, r.max_close_steps, r.max_lane_changes_per_min,
                      r.min_mean_speed_mph):
            assert f"{value:g}" in taught.objective
        assert "{" not in taught.objective
    d = _objective_dir(tmp_path / "o")
    assert O.Objective.load(d).adapter().name == "o"  # no adapter version: itself
    (d / "objective.yml").write_text("episode: short\n")
    with pytest.raises(O.ProxyError, match="episode must be one of timeline, compact, marked"):
        O.Objective.load(d)
    (d / "objective.yml").write_text("extend: conservative\n")
    with pytest.raises(O.ProxyError, match="unknown key 'extend'"):
        O.Objective.load(d)
    (d / "objective.yml").unlink()
    kid = tmp_path / "kid"
    kid.mkdir()
    (kid / "objective.yml").write_text(f"extends: {d}\nepisode: marked\n")
    (kid / "objective.txt").write_text("At most {max_lane_changes_per_min} changes a minute.\n")
    obj = O.Objective.load(kid)
    assert obj.task == "A car drives on a highway." and obj.rule == O.Objective.load(d).rule
    assert obj.objective == f"At most {obj.rule.max_lane_changes_per_min:g} changes a minute."


def test_episodes_round_trip_through_json(scene_factory):
    s = scene_factory
    ep = _episode(s, [("IDLE", s(ego_lane=1, n_lanes=3)), ("LANE_LEFT", s(ego_lane=0, n_lanes=3))])
    back = E.Episode.from_dict(json.loads(json.dumps(ep.to_dict())))
    assert back == ep and T.describe_episode(back) == T.describe_episode(ep)


@pytest.mark.parametrize("name", ["conservative", "aggressive"])
def test_shipped_objectives_load_and_their_examples_use_the_rho3_format(name):
    obj = O.Objective.load(name)
    assert obj.rule is not None and obj.name == name
    assert obj.task.startswith("Your autonomous agent is navigating a multi-lane highway")
    msgs = obj.messages("EPISODE")
    assert [m["role"] for m in msgs] == ["system", "user"]
    assert msgs[0]["content"] == f"{obj.task}\n\n{obj.objective}"
    assert msgs[1]["content"].startswith("EPISODE") and msgs[1]["content"].endswith(obj.question)
    examples = [line for line in obj.objective.splitlines() if line.startswith("Time ")]
    assert examples and all(TIMELINE.match(line) for line in examples)
    answers = re.findall(r"\? (Yes|No)$", obj.objective, re.M)
    assert sorted(set(answers)) == ["No", "Yes"]


def test_objective_errors_name_the_file(tmp_path):
    with pytest.raises(O.ProxyError, match="unknown objective 'nope'; choose one of "
                                           "adapter-aggressive, adapter-conservative, aggressive"):
        O.Objective.load("nope")
    d = _objective_dir(tmp_path / "o")
    (d / "question.txt").unlink()
    with pytest.raises(O.ProxyError, match="question.txt: missing"):
        O.Objective.load(d)
    d = _objective_dir(tmp_path / "o2", {"min_headway": 1.0})
    with pytest.raises(O.ProxyError, match="rule.yml: unknown key 'min_headway'"):
        O.Objective.load(d)
    d = _objective_dir(tmp_path / "o3")
    (d / "rule.yml").unlink()
    obj = O.Objective.load(d)
    assert obj.rule is None
    with pytest.raises(O.ProxyError, match="has no rule.yml"):
        J.make_judge("rules", obj)


def test_rules_judge_is_transparent(scene_factory):
    s = scene_factory
    rule = O.RuleThresholds(min_headway_s=1.0, max_close_steps=1, max_lane_changes_per_min=4,
                            min_mean_speed_mph=50)
    judge = J.RulesJudge(rule, "t")
    free = s(ego_lane=1, n_lanes=3)
    good = _episode(s, [("IDLE", free)] + [("IDLE", free)] * 29)
    assert judge.judge(good).raw == "Yes" and judge.judge(good).yes

    near = s(ego_lane=1, n_lanes=3, vehicles={1: {"ahead": (20.0, 24.0)}})
    tail = _episode(s, [("IDLE", free)] + [("IDLE", near)] * 2 + [("IDLE", free)] * 27)
    v = judge.judge(tail)
    assert not v.yes and v.raw == "No: headway under 1 s for 2 steps in a row (at most 1)"

    weave = [("IDLE", free)] + [("LANE_LEFT" if i % 2 else "LANE_RIGHT",
                                 s(ego_lane=1 + i % 2, n_lanes=3)) for i in range(30)]
    assert "lane changes in 30 s" in judge.judge(_episode(s, weave)).raw

    slow = s(ego_lane=1, speed=20.0, n_lanes=3)
    assert "mean speed 44.7 mph (at least 50)" in judge.judge(_episode(s, [("IDLE", slow)] * 31)).raw
    # just under the minimum: the number says so too (45.9, not a rounded 46 against 46)
    near_min = J.RulesJudge(dataclasses.replace(rule, min_mean_speed_mph=46))
    ep = _episode(s, [("IDLE", s(ego_lane=1, speed=20.5, n_lanes=3))] * 31)
    assert "mean speed 45.9 mph (at least 46)" in near_min.judge(ep).raw
    assert "mean speed 45.9 mph, minimum 46 (under)" in T.describe_episode_marked(
        ep, min_mean_speed_mph=46)

    crash = dataclasses.replace(free, crashed=True)
    assert judge.judge(_episode(s, [("IDLE", free), ("IDLE", crash)], truncated=False)).raw.startswith(
        "No: collision at 0:00")
    lenient = J.RulesJudge(dataclasses.replace(rule, allow_collision=True))
    assert lenient.judge(_episode(s, [("IDLE", free), ("IDLE", crash)] + [("IDLE", free)] * 29)).yes


def test_bad_settings_are_one_line_errors():
    with pytest.raises(O.ProxyError, match="unknown proxy weight 'llm'"):
        P.proxy_weights({"llm": 1.0})
    assert P.proxy_weights({}) == (0.0, 1.0)
    with pytest.raises(BackendError, match="judges with rules, llama, openai, transformers; got "
                                           "backend 'none'"):
        J.make_judge("none", O.Objective.load("conservative"))




class _Always:
    name = "always"

    def __init__(self, yes: bool) -> None:
        self.yes, self.calls = yes, 0

    def judge(self, episode, messages):
        self.calls += 1
        return J.Verdict(yes=self.yes, raw="Yes" if self.yes else "No", judge=self.name)


def _run_episode(env, seed=0):
    env.reset(seed=seed)
    rewards, infos, done = [], [], False
    while not done:
        _, r, term, trunc, info = env.step(ACTION_INDEX["IDLE"])
        rewards.append(r)
        infos.append({**info, "step_id": env.t})  # the id take_corrections names
        done = term or trunc
    return rewards, infos


@pytest.mark.parametrize("weights", [{}, {"env": 0.5, "proxy": 2.0}])
def test_reward_lands_on_the_last_step_only(weights):
    w_env, w_proxy = P.proxy_weights(weights)
    judge = _Always(True)
    env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"duration": 6}), judge,
                               O.Objective.load("conservative"), w_env, w_proxy)
    rewards, infos = _run_episode(env)
    env.close()
    env_r = [i["env_reward"] for i in infos]
    assert judge.calls == 1 and len(rewards) > 1
    assert rewards[:-1] == pytest.approx([w_env * r for r in env_r[:-1]])
    assert rewards[-1] == pytest.approx(w_env * env_r[-1] + w_proxy)
    assert ["episode_stats" in i for i in infos] == [False] * (len(infos) - 1) + [True]
    assert ["proxy" in i for i in infos] == [False] * (len(infos) - 1) + [True]
    st = infos[-1]["episode_stats"]
    assert set(E.EpisodeStats().summary()) <= set(st)
    assert st["shaped_return"] == pytest.approx(sum(rewards))
    assert st["env_return"] == pytest.approx(sum(env_r)) and st["length"] == len(rewards)
    assert st["proxy_verdict"] == 1.0 and st["llm_invalid"] == 0
    assert infos[-1]["proxy"]["text"].startswith("Episode: ")


def test_spread_credit_pays_every_step_and_hands_the_rewrites_over_once():
    judge = _Always(True)
    env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"duration": 5}), judge,
                               O.Objective.load("conservative"), w_env=0.5, credit="spread")
    rewards, infos = _run_episode(env)
    env_r = [i["env_reward"] for i in infos]
    ids = [i["step_id"] for i in infos]
    fixes = env.take_corrections()
    env.close()
    assert ids == list(range(1, len(infos) + 1)) and len(ids) > 1
    # known in time: the last step is returned with it, the earlier steps get it added
    assert rewards == pytest.approx([0.5 * r for r in env_r[:-1]] + [0.5 * env_r[-1] + 1.0])
    assert fixes == [(i, 1.0) for i in ids[:-1]]
    assert env.take_corrections() == []
    assert infos[-1]["episode_stats"]["shaped_return"] == pytest.approx(sum(0.5 * r + 1.0
                                                                             for r in env_r))
    with pytest.raises(O.ProxyError, match="choose one of last, spread"):
        P.ProxyRewardWrapper(make_raw_env("highway-fast-v0"), judge,
                             O.Objective.load("conservative"), credit="first")


class _Slow(_Always):
    """Answers only when released: the verdict of a judge still thinking."""

    def __init__(self, yes: bool) -> None:
        super().__init__(yes)
        import threading

        self.release = threading.Event()

    def judge(self, episode, messages):
        assert self.release.wait(10)
        return super().judge(episode, messages)


@pytest.mark.slow
def test_a_worker_judges_while_the_next_episode_runs():
    from concurrent.futures import ThreadPoolExecutor

    judge = _Slow(True)
    pool = ThreadPoolExecutor(1)
    env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"duration": 3}), judge,
                               O.Objective.load("conservative"), credit="spread", pool=pool)
    rewards, infos = _run_episode(env)
    assert "episode_stats" not in infos[-1] and rewards == [0.0] * len(rewards)
    assert env.take_corrections() == []  # not judged yet
    env.reset(seed=1)
    judge.release.set()
    late = env.finish()
    fixes = env.take_corrections()
    env.close()
    pool.shutdown()
    assert [i for i, _ in fixes] == [i["step_id"] for i in infos]
    assert {r for _, r in fixes} == {1.0}
    assert len(late) == 1 and late[0]["shaped_return"] == len(rewards)
    assert late[0]["proxy_verdict"] == 1.0 and late[0]["length"] == len(rewards)


@pytest.mark.slow
def test_a_late_verdict_with_last_credit_is_added_to_the_last_step_only():
    from concurrent.futures import ThreadPoolExecutor

    judge = _Slow(True)
    pool = ThreadPoolExecutor(1)
    env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"duration": 3}), judge,
                               O.Objective.load("conservative"), credit="last", pool=pool)
    _rewards, infos = _run_episode(env)
    judge.release.set()  # the verdict comes after the episode's last step
    late = env.finish()
    fixes = env.take_corrections()
    env.close()
    pool.shutdown()
    assert fixes == [(infos[-1]["step_id"], 1.0)]
    assert late[0]["shaped_return"] == 1.0


def test_proxy_runs_train_with_the_discount_fit_for_an_episode():
    from offline_llmrl.training import hyperparams

    assert hyperparams("dqn", "highway-fast-v0")["gamma"] == 0.8
    assert hyperparams("dqn", "highway-fast-v0", per_episode=True)["gamma"] == 0.97
    assert hyperparams("ppo", "highway-fast-v0", {"gamma": 0.9}, per_episode=True)["gamma"] == 0.9
    assert hyperparams("dqn", "highway-fast-v0", per_episode=True)["n_steps"] == 10
    assert "n_steps" not in hyperparams("dqn", "highway-fast-v0")
    # PPO's n_steps is its rollout length: the proxy entry of configs/ppo.yml leaves it alone
    assert hyperparams("ppo", "highway-fast-v0", per_episode=True)["n_steps"] == \
        hyperparams("ppo", "highway-fast-v0")["n_steps"]


def _tiny_proxy_dqn_buffer(tmp_path, credit: str):
    """The replay buffer of a 120-step proxy DQN (rules judge, 8-step episodes, a lenient
    objective, so crashes say No and safe episodes Yes), as saved with its run."""
    from stable_baselines3 import DQN

    obj = _objective_dir(tmp_path / "o", {"min_mean_speed_mph": 0, "max_close_steps": 8,
                                          "max_lane_changes_per_min": 60})
    cfg = TrainConfig.from_dict(dict(
        backend="rules", reward={"name": "proxy", "objective": str(obj), "credit": credit},
        timesteps=120, hyperparams=DQN_TINY, checkpoint_every=0, progress_bar=False,
        env_config={"duration": 8}))
    train(cfg, tmp_path / "run", argv=["test"])
    model = DQN.load(tmp_path / "run" / "model.zip")
    model.load_replay_buffer(tmp_path / "run" / "replay_buffer.pkl")
    return model.replay_buffer


@pytest.mark.slow
def test_a_proxy_dqn_learns_the_last_steps_verdict_from_the_episodes_first_step(tmp_path):
    """10-step returns: a sample from the first transition of a Yes episode of 8 steps carries
    the verdict paid on its last step, discounted; a crashed episode's carry nothing."""
    import numpy as np
    from stable_baselines3.common.buffers import NStepReplayBuffer

    buf = _tiny_proxy_dqn_buffer(tmp_path, "last")
    assert isinstance(buf, NStepReplayBuffer) and (buf.n_steps, buf.gamma) == (10, 0.97)
    rewards, dones = buf.rewards[:buf.pos, 0], buf.dones[:buf.pos, 0]
    start, seen = 0, set()
    for end in [i for i, d in enumerate(dones) if d or buf.timeouts[i, 0]]:
        verdict, n = float(rewards[end]), end + 1 - start
        assert not rewards[start:end].any(), "paid on the last step only"
        first = buf._get_samples(np.array([start]))
        assert float(first.rewards[0, 0]) == pytest.approx(verdict * 0.97 ** (n - 1), rel=1e-5)
        seen.add(verdict)
        start = end + 1
    assert seen == {0.0, 1.0}


@pytest.mark.slow
def test_a_verdict_reaches_every_transition_of_its_episode_in_the_replay_buffer(tmp_path):
    """DQN: each stored transition carries its episode's verdict, not only the last one."""
    buf = _tiny_proxy_dqn_buffer(tmp_path, "spread")
    rewards, dones = buf.rewards[:buf.pos, 0], buf.dones[:buf.pos, 0]
    with (tmp_path / "run" / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    start, verdicts = 0, []
    for end in [i for i, d in enumerate(dones) if d or buf.timeouts[i, 0]]:
        seg = rewards[start:end + 1]
        assert len(set(seg.tolist())) == 1, "one verdict for the whole episode"
        verdicts.append((float(seg[0]), len(seg)))
        start = end + 1
    assert [(float(r["shaped_return"]), int(r["length"])) for r in rows][:len(verdicts)] == \
        [(v * n, n) for v, n in verdicts]
    assert {v for v, _ in verdicts} == {0.0, 1.0}  # crashes say No, safe episodes Yes


@pytest.mark.slow
def test_ppo_gets_the_spread_verdict_into_its_rollout_before_the_advantages(tmp_path):
    """Every step of an episode that ended in the rollout is paid its Yes; the steps of the one
    still running when the rollout ends are not (its verdict is not known yet)."""
    from stable_baselines3 import PPO

    obj = _objective_dir(tmp_path / "o", {"allow_collision": True, "max_close_steps": 99,
                                          "max_lane_changes_per_min": 600})
    hp = {"n_steps": 40, "batch_size": 20, "n_epochs": 1, "policy_kwargs": {"net_arch": [8]}}
    cfg = TrainConfig.from_dict(dict(
        backend="rules", reward={"name": "proxy", "objective": str(obj), "credit": "spread"},
        algo="ppo", timesteps=80, hyperparams=hp, checkpoint_every=0, progress_bar=False,
        env_config={"duration": 6}, sim="highway-env"))  # the episode lengths it was sized on
    env = build_env(cfg)  # wired as train() wires a spread proxy run
    model = PPO("MlpPolicy", env=env, seed=0, verbose=0, rollout_buffer_class=DeferredRolloutBuffer,
                **hp)
    model.learn(80, callback=DeferredLabels(shaped_envs(env)))
    env.close()
    rewards = model.rollout_buffer.rewards[:, 0].tolist()
    starts = model.rollout_buffer.episode_starts[:, 0].tolist()
    cut = [i for i, s in enumerate(starts) if s]
    assert cut, "an episode started within the last rollout"
    head, tail = rewards[:cut[0]], rewards[cut[-1]:]
    middle = [rewards[a:b] for a, b in zip(cut, cut[1:], strict=False)]
    # (a truncated last step also holds gamma x the value of where it stopped: SB3's bootstrap)
    assert middle and all(r == 1.0 for seg in middle + [head] for r in seg[:-1])
    assert len(tail) > 1 and set(tail) == {0.0}  # still running at the rollout's end: no verdict


class _Recorder(_Always):
    """Says No and keeps what it was shown: each episode's facts and text."""

    def __init__(self) -> None:
        super().__init__(False)
        self.seen: list[tuple[int, str]] = []

    def judge(self, episode, messages):
        self.seen.append((len(episode.facts), messages[1]["content"]))
        return super().judge(episode, messages)


def test_a_no_verdict_leaves_the_env_term_and_a_new_episode_starts_clean():
    """Episode A, then B, then A again: the third verdict reads exactly what the first did."""
    judge = _Recorder()
    env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"duration": 4}), judge,
                               O.Objective.load("conservative"), w_env=0.5)
    runs = [_run_episode(env, seed=s) for s in (1, 2, 1)]
    env.close()
    for rewards, infos in runs:
        env_r = [i["env_reward"] for i in infos]
        assert rewards == pytest.approx([0.5 * r for r in env_r]) and sum(env_r) > 0
        assert infos[-1]["proxy"]["verdict"] == "No"
        assert infos[-1]["episode_stats"]["length"] == len(rewards)
    assert [n for n, _ in judge.seen] == [len(r) for r, _ in runs]
    assert judge.seen[2] == judge.seen[0] and judge.seen[1] != judge.seen[0]


def test_the_lane_change_column_counts_only_changes_the_road_allows():
    """The proxy run's ``lane_changes`` means what it means in every other run."""
    obj = O.Objective.load("conservative")
    one_lane = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"lanes_count": 1, "duration": 4}),
                                    _Always(True), obj)
    one_lane.reset(seed=0)
    info: dict = {}
    while "episode_stats" not in info:
        *_, info = one_lane.step(ACTION_INDEX["LANE_LEFT"])
    one_lane.close()
    assert info["episode_stats"]["lane_changes"] == 0

    env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"lanes_count": 3, "duration": 4}),
                               _Always(True), obj)
    env.reset(seed=0)
    side = next(a for a in ("LANE_LEFT", "LANE_RIGHT")
                if a in env._scene.available_actions)
    actions = iter([side] + ["IDLE"] * 10)
    info = {}
    while "episode_stats" not in info:
        *_, info = env.step(ACTION_INDEX[next(actions)])
    env.close()
    assert info["episode_stats"]["lane_changes"] == 1


_NO_LLAMA = importlib.util.find_spec("llama_cpp") is None
_NO_MODEL = not default_model_path().exists()
needs_llama = pytest.mark.skipif(
    _NO_LLAMA or _NO_MODEL,
    reason="llama-cpp-python is not installed" if _NO_LLAMA
    else f"bundled model {default_model_path()} missing (offline-llmrl models fetch)")


@pytest.fixture(scope="module")
def llama_judge():
    judge = J.make_judge("llama", O.Objective.load("conservative"), cache=False)
    yield judge
    judge.close()


@pytest.mark.llama
@needs_llama
@pytest.mark.slow
def test_llama_judge_answers_only_yes_or_no(llama_judge):
    msgs = [{"role": "system", "content": "Reply with the single word banana."},
            {"role": "user", "content": "What fruit is yellow?"}]
    first = llama_judge.judge(None, msgs)
    assert first.raw in ("Yes", "No") and first.valid
    assert llama_judge.judge(None, msgs).raw == first.raw


@pytest.mark.llama
@needs_llama
@pytest.mark.slow
def test_proxy_training_with_the_llama_judge(tmp_path, monkeypatch):
    """The bundled judge answers in its worker while DQN drives on; every episode's row and
    verdict arrive, also those still being judged when training stops."""
    from stable_baselines3 import DQN

    monkeypatch.setenv("OFFLINE_LLMRL_CACHE", str(tmp_path / "decisions.sqlite"))
    cfg = TrainConfig.from_dict(dict(backend="llama", reward="proxy", objective="conservative",
                                     env_config={"duration": 4}, timesteps=24,
                                     hyperparams=DQN_TINY, checkpoint_every=0,
                                     progress_bar=False))
    summary = train(cfg, tmp_path / "run", argv=["test"])
    with (tmp_path / "run" / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert summary["episodes"] == len(rows) >= 6
    assert sum(int(r["length"]) for r in rows) == 24  # the last episode ended at step 24
    assert {float(r["shaped_return"]) for r in rows} <= {0.0, 1.0}
    assert all(r["llm_invalid"] == "0" for r in rows)
    model = DQN.load(tmp_path / "run" / "model.zip")
    model.load_replay_buffer(tmp_path / "run" / "replay_buffer.pkl")
    stored = model.replay_buffer.rewards[:24, 0]
    # what arrived before the end reached the buffer; the rows hold every verdict
    assert stored.sum() <= sum(float(r["shaped_return"]) for r in rows)


@pytest.mark.llama
@needs_llama
@pytest.mark.slow
def test_the_verdict_cache_answers_without_calling_the_model(tmp_path):
    from offline_llmrl.cache import unwrap

    obj = O.Objective.load("conservative")
    cache = tmp_path / "decisions.sqlite"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(cache))
        judge = J.make_judge("llama", obj)
        env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"duration": 3}), judge,
                                   judge.objective or obj)
        rng = random.Random(0)
        first = EV.rollout_verdicts(lambda _o: rng.randrange(5), env, 2, seed=3)
        model = unwrap(judge.backend)
        calls = model.stats["calls"]
        assert calls == 2
        rng = random.Random(0)
        again = EV.rollout_verdicts(lambda _o: rng.randrange(5), env, 2, seed=3)
        env.close()
    assert model.stats["calls"] == calls  # both answered from the cache
    assert [v["verdict"] for v in again] == [v["verdict"] for v in first]
    assert [v["text"] for v in again] == [v["text"] for v in first]
    assert judge.backend.cache.hits >= 2


@pytest.fixture(scope="module")
def proxy_run(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("proxy_run")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(root / "decisions.sqlite"))
        cfg = TrainConfig.from_dict(dict(backend="rules", reward="proxy", objective="conservative",
                                         timesteps=100, hyperparams=DQN_TINY, checkpoint_every=0,
                                         progress_bar=False))
        summary = train(cfg, root / "run", argv=["offline-llmrl", "train", "--reward", "proxy"])
    return root / "run", summary


@pytest.mark.slow
def test_short_training_run_with_the_proxy_reward(proxy_run):
    run, summary = proxy_run
    assert summary["timesteps"] == 100 and summary["episodes"] >= 1
    with (run / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == summary["episodes"]
    assert {float(r["shaped_return"]) for r in rows} <= {0.0, 1.0}  # on the last step
    assert all(r["llm_agreement"] == "nan" for r in rows)
    cfg = yaml.safe_load((run / "config.yml").read_text())
    assert cfg["reward"]["name"] == "proxy" and cfg["reward"]["objective"] == "conservative"


@pytest.mark.slow
def test_judge_run_and_the_judge_command(proxy_run):
    from typer.testing import CliRunner

    from offline_llmrl.cli.app import app
    from offline_llmrl.cli.options import CliError

    run, _ = proxy_run
    verdicts = EV.judge_run(run, episodes=2, seed=5)
    assert [v["seed"] for v in verdicts] == [5, 6]
    assert all(v["judge"] == "rules-conservative" for v in verdicts)
    assert all(v["text"].startswith("Episode: ") for v in verdicts)
    assert verdicts == EV.judge_run(run, episodes=2, seed=5)

    runner = CliRunner()
    res = runner.invoke(app, ["judge", str(run), "--episodes", "2", "--seed", "5", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["verdicts"] == verdicts and out["yes_rate"] == EV.yes_rate(verdicts)
    for v in out["verdicts"]:  # the rules judge's reasons: every rule broken, none for a Yes
        assert (v["verdict"] == "Yes") == (v["reasons"] == [])
        assert all(r in v["raw"] for r in v["reasons"])
    res = runner.invoke(app, ["judge", str(run), "--episodes", "1", "--objective", "aggressive"])
    assert res.exit_code == 0 and "episode 1 (seed 100):" in res.output and "Time 0:00" in res.output
    res = runner.invoke(app, ["judge", str(run), "--episodes", "0"])
    assert isinstance(res.exception, CliError) and "--episodes must be positive" in str(res.exception)
    res = runner.invoke(app, ["judge", str(run), "--backend", "none"])
    assert isinstance(res.exception, CliError) and "choose one of rules, llama" in str(res.exception)


@pytest.mark.slow
def test_judge_run_on_a_combined_reward_run(trained_run):
    """The run's own rules judge reads the episodes that evaluation plays on the same seeds."""
    verdicts = EV.judge_run(trained_run, episodes=3)
    assert [v["judge"] for v in verdicts] == ["rules-conservative"] * 3
    for v in verdicts:
        assert (v["verdict"] == "Yes") == (v["raw"] == "Yes")
        if v["collision"]:
            assert v["verdict"] == "No" and "collision at" in v["raw"]
    ev = EV.evaluate_run(trained_run, episodes=3, seed=100)
    assert sum(v["collision"] for v in verdicts) / 3 == ev["collision_rate"]
    assert sum(v["length"] for v in verdicts) / 3 == ev["mean_episode_length"]


@pytest.mark.slow
def test_a_slow_judge_holds_the_driving_back_to_a_bounded_lag():
    """At most ``max_pending`` episodes wait for a verdict: the next episode's end waits for
    the oldest one, whose row and correction then come with that step."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    judge = _Slow(True)
    pool = ThreadPoolExecutor(1)
    env = P.ProxyRewardWrapper(make_raw_env("highway-fast-v0", {"duration": 2}), judge,
                               O.Objective.load("conservative"), credit="last", pool=pool,
                               max_pending=1)
    _run_episode(env, seed=0)
    assert len(env._pending) == 1  # one may wait: the next episode drives on
    ended = threading.Event()
    infos: list = []
    runner = threading.Thread(target=lambda: (infos.extend(_run_episode(env, seed=1)[1]),
                                              ended.set()))
    runner.start()
    assert not ended.wait(1.0), "a second pending verdict must wait for the first"
    judge.release.set()
    assert ended.wait(10)
    runner.join()
    late = infos[-1]["late_episode_stats"]  # the first episode's row, at least, came with it
    # the second verdict, once the judge is free, may be in by its own last step: then its
    # row comes with that step, else later
    own = [infos[-1]["episode_stats"]] if "episode_stats" in infos[-1] else []
    assert late and [row["proxy_verdict"] for row in late + own + env.finish()] == [1.0, 1.0]
    env.close()
    pool.shutdown()
    with pytest.raises(O.ProxyError, match="max_pending must be at least 1"):
        P.ProxyRewardWrapper(make_raw_env("highway-fast-v0"), judge,
                             O.Objective.load("conservative"), max_pending=0)
