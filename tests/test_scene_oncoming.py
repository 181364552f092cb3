"""Two-way traffic: an oncoming car is marked, closes at the sum of both speeds, and every rule,
text and projection reads it so (checked against highway-env's own two-way-v0 road)."""

from __future__ import annotations

import json
import math

import pytest

from offline_llmrl.actions import ACTION_INDEX
from offline_llmrl.env import make_raw_env
from offline_llmrl.projection import rank_projections
from offline_llmrl.prompts import describe, describe_compact
from offline_llmrl.scene import (
    DEFAULT_HEADWAYS,
    Ego,
    LaneView,
    Neighbour,
    Scene,
    assess,
    lane_change_safe,
)

L = 5.0


@pytest.fixture(scope="module")
def two_way_states():
    """Seeded two-way-v0 states: (scene, the env's vehicles by scene id)."""
    env = make_raw_env("two-way-v0", {})
    out = []
    for seed in range(4):
        env.reset(seed=seed)
        for _ in range(14):
            scene = Scene.from_env(env)
            road = env.unwrapped.road
            out.append((scene, {f"veh{i}": v for i, v in enumerate(road.vehicles)}))
            _, _, term, trunc, _ = env.step(ACTION_INDEX["SLOWER"])  # no crash into the lead
            if term or trunc:
                break
    env.close()
    return out


def _neighbours(scene):
    for lv in scene.lanes:
        for where, nb in (("ahead", lv.ahead), ("behind", lv.behind)):
            if nb is not None:
                yield lv, where, nb


def test_oncoming_is_what_highway_env_drives_against_the_ego(two_way_states):
    marked = same = 0
    for scene, vehicles in two_way_states:
        ego_heading = vehicles["veh0"].heading
        for _, _, nb in _neighbours(scene):
            against = math.cos(vehicles[nb.id].heading - ego_heading) < 0
            assert nb.oncoming == against, (nb, vehicles[nb.id].heading)
            marked += against
            same += not against
    assert marked >= 5 and same >= 5  # both kinds were met, else the test says nothing


def test_oncoming_is_in_the_json_and_the_text_with_its_closing_speed(two_way_states):
    found = 0
    for scene, _ in two_way_states:
        d = scene.to_dict()
        text, compact = describe(scene), describe_compact(scene)
        for lv, where, nb in _neighbours(scene):
            entry = d["lanes"][lv.index][where]
            assert entry.get("oncoming", False) is nb.oncoming
            assert Scene.from_dict(json.loads(json.dumps(d))) == scene
            if nb.oncoming and where == "ahead":
                found += 1
                closing = scene.ego.speed + nb.speed
                assert (f"{nb.id} is oncoming at {nb.speed:.1f}m/s on lane_{lv.index}, "
                        f"{nb.distance:.1f} m in front of ego car, closing at "
                        f"{closing:.1f}m/s") in text
                if lv.index in (scene.ego.lane - 1, scene.ego.lane):
                    assert "ahead, oncoming" in compact
    assert found >= 3


def test_the_lane_change_rule_uses_the_closing_speed(two_way_states):
    """Left into the opposite lane: safe only when the gap beats 3 s at both speeds summed."""
    checked = 0
    for scene, _ in two_way_states:
        left = scene.lane(scene.ego.lane - 1)
        if left is None or left.ahead is None or not left.ahead.oncoming:
            continue
        closing = scene.ego.speed + left.ahead.speed
        assert scene.safety.lane_left == (left.ahead.distance - L > 3.0 * closing)
        checked += 1
    assert checked >= 3


def test_an_oncoming_car_makes_a_gap_unsafe_that_a_slower_one_leaves_safe():
    """The issue's case: an oncoming car at 22 m/s against an ego at 30, 100 m ahead in the
    left lane: the closing speed is 52 m/s (100 m in under 2 s), not 8 m/s."""
    ego = Ego(lane=1, x=0.0, speed=30.0)
    ahead = LaneView(1, None, None)
    slower = Neighbour("veh5", 100.0, 22.0)
    oncoming = Neighbour("veh5", 100.0, 22.0, oncoming=True)
    assert lane_change_safe(30.0, LaneView(0, slower, None)) is True
    assert lane_change_safe(30.0, LaneView(0, oncoming, None)) is False
    # behind the ego an oncoming car drives away: it never blocks a lane change
    assert lane_change_safe(30.0, LaneView(0, None, Neighbour("veh6", 6.0, 25.0, True))) is True

    def scene(nb):
        lanes = (LaneView(0, nb, None), ahead)
        return Scene(ego, lanes, assess(ego, lanes, DEFAULT_HEADWAYS),
                     ("LANE_LEFT", "IDLE", "FASTER", "SLOWER"))

    levels = {kind: {p.action: p for p in rank_projections(scene(nb))}
              for kind, nb in (("slower", Neighbour("veh5", 60.0, 22.0)),
                               ("oncoming", Neighbour("veh5", 60.0, 22.0, oncoming=True)))}
    assert levels["slower"]["LANE_LEFT"].level < levels["oncoming"]["LANE_LEFT"].level
    assert levels["oncoming"]["LANE_LEFT"].level == 3  # a crash within the 3 s horizon
    assert rank_projections(scene(Neighbour("veh5", 60.0, 22.0, oncoming=True)))[0].action != (
        "LANE_LEFT")


def test_a_one_way_road_has_no_oncoming_key():
    env = make_raw_env("highway-fast-v0", {})
    env.reset(seed=0)
    d = Scene.from_env(env).to_dict()
    env.close()
    assert "oncoming" not in json.dumps(d)
