"""The ``lookahead`` backend: its projection on hand-built scenes, its invariants on real states,
its marks in the ``adapter-lookahead-*`` prompts, and a run trained on it."""

from __future__ import annotations

import dataclasses
import json

import pytest

from offline_llmrl.actions import ACTION_INDEX
from offline_llmrl.backends import LLM_BACKENDS, RULE_BACKENDS, backend_from_name
from offline_llmrl.backends.lookahead import LookaheadBackend, rank
from offline_llmrl.env import episode_steps, make_raw_env
from offline_llmrl.finetune.data import make_teachers, teacher_style, variant_for
from offline_llmrl.projection import STYLE_HORIZONS, Horizon, project, rank_projections
from offline_llmrl.prompts import PromptTemplate, describe_lookahead
from offline_llmrl.scene import Scene
from tests.conftest import read_lookahead_text


def _decide(scene, mode="one", style="default"):
    request = PromptTemplate.load("default").render(scene, None, mode)
    return LookaheadBackend(style).decide(request)


@pytest.mark.parametrize("style", ["default", "conservative", "aggressive"])
@pytest.mark.slow
def test_never_picks_a_projected_crash_when_another_action_is_clear_of_it(env_scenes, style):
    """On real states: the answer is available, not a projected crash whenever some available
    action does not crash, and the second answer differs from the first."""
    h = STYLE_HORIZONS[style]
    backend = LookaheadBackend(style)
    template = PromptTemplate.load("default")
    had_crash_option = 0
    for scene in env_scenes:
        projections = {a: project(scene, a, h) for a in scene.available_actions}
        d = backend.decide(template.render(scene, None, "two"))
        assert d.best in scene.available_actions
        if not all(p.crashes for p in projections.values()):
            assert not projections[d.best].crashes, (d.best, projections)
        had_crash_option += any(p.crashes for p in projections.values())
        if len(scene.available_actions) > 1:
            assert d.second in scene.available_actions and d.second != d.best
        # the best level first, always
        order = rank(scene, h)
        levels = [projections[a].level for a in order]
        assert levels == sorted(levels)
    assert had_crash_option > 0, "no state had a crashing action: the invariant was not exercised"


def test_ranking_is_deterministic(env_scenes):
    """Same scene, same order: across calls, fresh backends and a copy of the scene."""
    for scene in env_scenes[:40]:
        first = rank(scene)
        assert rank(dataclasses.replace(scene)) == first
        again = LookaheadBackend().decide(PromptTemplate.load("default").render(scene, None, "two"))
        assert [again.best, again.second][: len(first)] == (first + first)[:2][: len(first)]


FREE = {}
SLOW_CLOSE = {"ahead": (22.0, 15.0)}  # 10 m/s slower, 17 m of free road: keeping speed hits it
ALONGSIDE = {"ahead": (2.0, 25.0)}  # a car level with the ego in the next lane


def test_a_slow_car_close_ahead_is_a_crash_to_keep_speed_for(scene_factory):
    scene = scene_factory(n_lanes=1, vehicles={0: SLOW_CLOSE})
    assert project(scene, "IDLE").crashes
    assert project(scene, "FASTER").crashes
    assert rank(scene)[0] == "SLOWER"


def test_blocked_lane_goes_to_the_clear_neighbour_not_the_occupied_one(scene_factory):
    """Left lane has a car alongside (a lane change into it crashes); right lane is empty."""
    scene = scene_factory(n_lanes=3, ego_lane=1, vehicles={1: SLOW_CLOSE, 0: ALONGSIDE, 2: FREE})
    assert project(scene, "LANE_LEFT").crashes
    assert not project(scene, "LANE_RIGHT").crashes
    assert rank(scene)[0] == "LANE_RIGHT"


def test_free_road_speeds_up_and_keeps_the_lane(scene_factory):
    scene = scene_factory(n_lanes=3, ego_lane=1)
    order = rank(scene)
    assert order[0] == "FASTER"
    assert order.index("IDLE") < order.index("LANE_LEFT")  # a lane change that gains nothing


def test_a_neighbour_changing_into_the_ego_lane_counts_in_it(scene_factory):
    """The same scene with the right lane's car merging in front of the ego: keeping speed
    becomes unsafe only when the merge is known (``Scene.extra["merging"]``)."""
    plain = scene_factory(n_lanes=2, ego_lane=0, vehicles={1: {"ahead": (12.0, 20.0)}})
    merging_id = plain.lanes[1].ahead.id
    merging = dataclasses.replace(plain, extra={"merging": {merging_id: 0}})
    assert project(plain, "IDLE").level == 0
    assert project(merging, "IDLE").level > 0
    assert rank(merging)[0] == "SLOWER"


def test_a_car_behind_brakes_for_a_slowing_ego_unless_it_cannot(scene_factory):
    """A car behind in the own lane brakes for the ego, as highway-env's IDM does: at the
    intersection's speeds (ego 5 m/s stopping, a car 18 m behind at 6 m/s) slowing is no crash,
    where a car kept at its speed would drive through the stopped ego 3.5 s later (the look-ahead
    then took FASTER into crossing traffic instead). One 20 m behind at 30 m/s cannot stop
    behind an ego that slows from 20 m/s to a standstill."""
    slow = scene_factory(n_lanes=1, speed=5.0, vehicles={0: {"behind": (18.0, 6.0)}},
                         available=("SLOWER", "IDLE", "FASTER"))
    slow = dataclasses.replace(slow, extra={"target_speeds": (0.0, 4.5, 9.0)})
    assert not project(slow, "SLOWER", STYLE_HORIZONS["conservative"]).crashes
    fast = scene_factory(n_lanes=1, speed=20.0, vehicles={0: {"behind": (20.0, 30.0)}},
                         available=("SLOWER", "IDLE"))
    fast = dataclasses.replace(fast, extra={"target_speeds": (0.0, 20.0)})
    assert project(fast, "SLOWER").crashes
    assert not project(fast, "IDLE").crashes  # it brakes to the ego's 20 m/s in 10 m of its 15


def test_styles_look_ahead_differently(scene_factory):
    """A lead 45 m ahead, 5 m/s slower: aggressive sees it clear, conservative does not."""
    scene = scene_factory(n_lanes=1, vehicles={0: {"ahead": (45.0, 20.0)}})
    assert project(scene, "IDLE", STYLE_HORIZONS["aggressive"]).level == 0
    assert project(scene, "IDLE", STYLE_HORIZONS["conservative"]).level > 0


def test_scene_from_env_carries_what_the_projection_reads():
    env = make_raw_env("highway-fast-v0")
    try:
        env.reset(seed=3)
        scene = Scene.from_env(env)
        assert scene.extra["target_speeds"] == (20.0, 25.0, 30.0)
        assert scene.extra["target_speed"] == pytest.approx(float(env.unwrapped.vehicle.target_speed))
        assert isinstance(scene.extra["merging"], dict)
        assert "extra" not in json.dumps(scene.to_dict())  # not part of the JSON form
    finally:
        env.close()


@pytest.mark.slow
def test_driving_by_its_own_answers_crashes_less_than_the_rules_driver():
    """The look-ahead as a driver on 8 seeded episodes: no more crashes than the rules driver
    (the rules driver crashes in most of these; the look-ahead in at most one)."""
    from offline_llmrl.backends.rules import rank as rules_rank

    env = make_raw_env("highway-fast-v0")
    crashes = {}
    try:
        for name, ranker in (("lookahead", rank), ("rules", rules_rank)):
            n = 0
            def act(obs, r=ranker):
                return ACTION_INDEX[r(Scene.from_env(env))[0]]

            for ep in range(8):
                for _ in episode_steps(env, act, 300 + ep):
                    pass
                n += bool(env.unwrapped.vehicle.crashed)
            crashes[name] = n
    finally:
        env.close()
    assert crashes["lookahead"] <= 1, crashes
    assert crashes["lookahead"] < crashes["rules"], crashes


def test_lookahead_marks_carry_the_decision(env_scenes):
    """Reading the ``adapter-lookahead-*`` text by its own rule gives the backend's answer."""
    t = PromptTemplate.load("adapter-lookahead-conservative")
    assert (t.scene_format, t.style) == ("lookahead", "conservative")
    checked = all_crash = 0
    for scene in env_scenes:
        text = describe_lookahead(scene, t.horizon)
        line = text.splitlines()[-1]
        assert line.startswith("Actions, 4 s ahead: ")
        expected = rank_projections(scene, t.horizon)
        assert read_lookahead_text(text, scene.available_actions) == expected[0].action, line
        checked += 1
        all_crash += expected[0].level == 3  # every action crashes: the times decide
    assert checked >= 60 and all_crash >= 1, (checked, all_crash)


UNSAFE = {"lane_left": None, "lane_right": None, "accelerate": False, "keep_speed": False,
          "decelerate": False}


def test_lookahead_names_when_every_action_crashes():
    """Where every action crashes the look-ahead takes the latest crash, so the text names each
    one's time; where some action is clear of it, a crash mark stays bare."""
    def scene(lanes, actions):
        return Scene.from_dict({
            "ego": {"lane": 0, "x": 0.0, "speed": 30.0},
            "lanes": [{"index": 0, "ahead": {"id": "v1", "distance": 40.0, "speed": 5.0},
                       "behind": None}] + [{"index": 1, "ahead": None, "behind": None}] * lanes,
            "safety": UNSAFE, "available_actions": actions})

    trapped = scene(0, ["IDLE", "SLOWER"])
    line = describe_lookahead(trapped, Horizon()).splitlines()[-1]
    assert line == "Actions, 3 s ahead: IDLE (crash in 1.5 s), SLOWER (crash in 1.75 s).", line
    assert rank(trapped)[0] == "SLOWER"  # the later crash, against the tie order's IDLE
    free = describe_lookahead(scene(1, ["IDLE", "LANE_RIGHT", "SLOWER"]), Horizon())
    assert free.splitlines()[-1] == ("Actions, 3 s ahead: IDLE (crash), "
                                     "LANE_RIGHT (very tight), SLOWER (crash)."), free


def test_lookahead_is_a_rule_backend_and_a_teacher():
    assert "lookahead" in RULE_BACKENDS and "lookahead" not in LLM_BACKENDS
    b = backend_from_name("lookahead", style="aggressive")
    assert b.model_id == "lookahead-aggressive"
    v = variant_for("lookahead-conservative")
    assert v == "adapter-lookahead-conservative" and teacher_style(v) == "conservative"
    teachers = make_teachers([v], "lookahead")
    assert teachers[v].model_id == "lookahead-conservative"


@pytest.mark.slow
def test_train_on_the_lookahead_backend(tmp_path):
    """A tiny DQN run on the combined reward with the look-ahead: decisions reach every step."""
    from offline_llmrl.config import TrainConfig
    from offline_llmrl.training import train

    tiny = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500}

    cfg = TrainConfig.from_dict({"timesteps": 60, "reward": {"name": "combined"},
                                 "llm": {"backend": "lookahead"}, "checkpoint_every": 0,
                                 "hyperparams": tiny, "progress_bar": False})
    out = tmp_path / "run"
    train(cfg, out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timesteps"] >= 60
    import csv
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert rows and all(int(r["llm_calls"]) == int(r["length"]) for r in rows)
    assert all(int(r["llm_invalid"]) == 0 for r in rows)
