"""Each env acts with its own meta-actions: intersection-v0's SLOWER, IDLE, FASTER (indices
0-2) are read, prompted, scored and evaluated by the env's own indices; continuous envs are
refused in one line that says why."""

from __future__ import annotations

import pytest

from offline_llmrl.actions import ACTION_NAMES, env_action_index, env_actions
from offline_llmrl.backends.rules import RulesBackend, rank
from offline_llmrl.env import EnvError, env_ids, make_raw_env
from offline_llmrl.evaluation import evaluate_policy
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.rewards.shaping import make_shaped_env
from offline_llmrl.scene import Scene

TEMPLATE = PromptTemplate.load("default")
LONGITUDINAL = {0: "SLOWER", 1: "IDLE", 2: "FASTER"}


def test_the_offered_envs_are_the_discrete_meta_action_ones():
    ids = env_ids()
    assert {"intersection-v0", "two-way-v0", "exit-v0", "u-turn-v0", "merge-v0"} <= set(ids)
    assert not [i for i in ids if "multi-agent" in i or i.startswith(("racetrack", "parking"))]


@pytest.mark.parametrize("env_id", ["racetrack-v0", "parking-v0"])
def test_a_continuous_env_is_refused_saying_why(env_id):
    with pytest.raises(EnvError) as e:
        make_raw_env(env_id)
    msg = str(e.value)
    assert "\n" not in msg and "acts with continuous actions (Box(" in msg
    assert "discrete meta-actions" in msg and "intersection-v0" in msg


def test_intersection_scenes_offer_only_its_own_actions():
    env = make_raw_env("intersection-v0", {"duration": 8})
    assert env_actions(env) == LONGITUDINAL
    seen = set()
    for seed in range(3):
        env.reset(seed=seed)
        for i in range(6):
            scene = Scene.from_env(env)
            own = {LONGITUDINAL[a] for a in env.unwrapped.get_available_actions()}
            assert set(scene.available_actions) == own
            seen |= own
            text = TEMPLATE.render(scene, "IDLE").messages[-1]["content"]
            offered = text.split("Available Actions:")[1]
            assert "LANE_LEFT" not in offered and "LANE_RIGHT" not in offered
            _, _, term, trunc, _ = env.step(i % 3)
            if term or trunc:
                break
    env.close()
    assert seen == {"SLOWER", "IDLE", "FASTER"}


def test_the_shaped_reward_scores_the_envs_own_action():
    """Index 0 is SLOWER in intersection-v0 (LANE_LEFT on the highway): doing what the rules
    rank first, by the env's own index, earns the absolute reward's full point."""
    env = make_shaped_env("intersection-v0", {"duration": 8}, RulesBackend(), "absolute",
                          TEMPLATE, overlap=False)
    index = env_action_index(env)
    scored = 0
    for seed in range(3):
        env.reset(seed=seed)
        for i in range(5):
            scene = Scene.from_env(env)
            best = rank(scene)[0]
            other = next(a for a in scene.available_actions if a != best)
            action = best if i % 2 else other
            _, reward, term, trunc, _ = env.step(index[action])
            assert reward == (1.0 if action == best else 0.0), (action, best, reward)
            scored += 1
            if term or trunc:
                break
    env.close()
    assert scored >= 8


def test_evaluation_reads_the_policys_action_by_the_envs_own_index():
    env = make_raw_env("intersection-v0", {"duration": 6})
    index = env_action_index(env)

    def rules_policy(_obs):
        return index[rank(Scene.from_env(env))[0]]

    out = evaluate_policy(rules_policy, env, episodes=2, seed=10_000)
    env.close()
    assert out["rules_agreement"] == 1.0
    assert out["lane_changes_per_episode"] == 0.0


def test_highway_keeps_its_five():
    env = make_raw_env("highway-fast-v0")
    assert env_actions(env) == ACTION_NAMES
    env.close()


def test_an_exit_road_of_one_lane_is_refused_before_highway_env_fails_on_it():
    with pytest.raises(EnvError, match="the exit road needs at least 2 lanes"):
        make_raw_env("exit-v0", {"lanes_count": 1})
    make_raw_env("exit-v0", {"lanes_count": 2}).close()


def test_an_intersection_env_does_not_change_the_traffic_of_the_envs_made_after_it():
    """highway-env's intersection env sets its jam distance and accelerations on IDMVehicle
    itself at every reset; an env made after it in the same process (a grid worker, a mixed
    fine-tune) drives its traffic as highway-env's own values say, so its states are the same
    as without the intersection before it."""
    from highway_env.vehicle.behavior import IDMVehicle

    def highway_state() -> dict:
        env = make_raw_env("highway-fast-v0", {"vehicles_density": 2.0})
        env.reset(seed=3)
        for _ in range(6):
            env.step(1)
        state = Scene.from_env(env).to_dict()
        env.close()
        return state

    before = highway_state()
    junction = make_raw_env("intersection-v0")
    junction.reset(seed=0)
    assert (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX) == (7, 6)  # its own values
    after = highway_state()
    junction.close()
    assert (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX) != (7, 6)
    assert after == before


def test_probe_on_intersection_counts_over_its_own_three_actions(capsys):
    """``probe --env intersection-v0``: the shares and the confusion matrix hold SLOWER, IDLE and
    FASTER only, the previous action the prompt names is one of them, and ``--teacher
    lookahead`` compares with the look-ahead of the prompt's style."""
    import json

    from conftest import cli

    from offline_llmrl.probe import probe, sample_states

    scenes = sample_states(6, seed=3, env_id="intersection-v0")
    seen = []

    class Recorder(RulesBackend):
        def decide(self, request):
            seen.append(request.last_action)
            return super().decide(request)

    res = probe(Recorder(), scenes, PromptTemplate.load("default"))
    assert list(res["action_share"]) == ["IDLE", "FASTER", "SLOWER"]
    assert list(res["confusion"]) == ["IDLE", "FASTER", "SLOWER"]
    assert set(seen) <= {"IDLE", "FASTER", "SLOWER"} and len(set(seen)) > 1
    assert res["agreement"] == 1.0 and abs(sum(res["action_share"].values()) - 1) < 1e-9
    assert cli("probe", "--backend", "rules", "--env", "intersection-v0", "--states", "4",
               "--teacher", "lookahead", "--prompt", "conservative", "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert out["env_id"] == "intersection-v0" and out["teacher"] == "lookahead-conservative"
    assert set(out["action_share"]) <= {"IDLE", "FASTER", "SLOWER"}
    assert cli("probe", "--backend", "rules", "--env", "racetrack-v0") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: racetrack-v0 acts with continuous actions") and "\n" not in err
