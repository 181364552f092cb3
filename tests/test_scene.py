"""``Scene`` against highway-env itself, its JSON form, and the headway safety rules."""

from __future__ import annotations

import dataclasses
import json

import pytest

from offline_llmrl.env import make_raw_env
from offline_llmrl.scene import (
    Headways,
    LaneView,
    Neighbour,
    Safety,
    Scene,
    accelerate_safe,
    decelerate_safe,
    keep_speed_safe,
    lane_change_safe,
    safe_actions,
)

L = 5.0  # vehicle length of the reference formulas
# the default tier steps two seeds per lane count and one highway-v0 state; the rest are slow
CASES = [pytest.param(("highway-fast-v0", n, seed, 3), marks=[pytest.mark.slow] if seed >= 2 else [])
         for n in (1, 2, 3, 5, 8) for seed in range(6)]
CASES += [pytest.param(("highway-v0", n, seed, 2),
                       marks=[] if (n, seed) == (3, 0) else [pytest.mark.slow])
          for n in (1, 3, 8) for seed in range(3)]


def expected_safety(scene: Scene) -> Safety:
    """The paper's rules, written out again independently of scene.py."""
    v = scene.ego.speed
    by = {lv.index: lv for lv in scene.lanes}
    lead = by[scene.ego.lane].ahead

    def change(i):
        if i not in by:
            return None
        a, b = by[i].ahead, by[i].behind
        ok_a = a is None or a.distance - L > 3 * (v - a.speed)
        ok_b = b is None or b.distance - L > 3 * (b.speed - v)
        return ok_a and ok_b

    return Safety(
        lane_left=change(scene.ego.lane - 1),
        lane_right=change(scene.ego.lane + 1),
        accelerate=lead is None or lead.distance - 2 * L > 5 * (v + 4 - lead.speed),
        keep_speed=lead is None or lead.distance - 2 * L > 5 * (v - lead.speed),
        decelerate=lead is None or lead.distance - L > 3 * (v - lead.speed - 3),
    )


def _index(road, vehicle) -> int:
    return next(i for i, w in enumerate(road.vehicles) if w is vehicle)


def _nearest(road, ego, lane):
    """The nearest other vehicle on ``lane`` level with or ahead of the ego, and the nearest
    behind it, found by hand from every vehicle's position (not highway-env's lookup)."""
    s_ego = lane.local_coordinates(ego.position)[0]
    front = rear = None
    for v in road.vehicles:
        if v is ego:
            continue
        s_v, lat = lane.local_coordinates(v.position)
        if not lane.on_lane(v.position, s_v, lat, margin=1):
            continue
        if s_v >= s_ego and (front is None or s_v < front[0]):
            front = (s_v, v)
        if s_v < s_ego and (rear is None or s_v > rear[0]):
            rear = (s_v, v)
    return (front[1] if front else None), (rear[1] if rear else None)


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c[0]}-lanes{c[1]}-seed{c[2]}")
def stepped_env(request):
    env_id, lanes, seed, steps = request.param
    env = make_raw_env(env_id, {"lanes_count": lanes})
    env.reset(seed=seed)
    idle = env.unwrapped.action_type.actions_indexes["IDLE"]
    for _ in range(steps):
        env.step(idle)
    yield env, lanes
    env.close()


@pytest.mark.slow
def test_scene_matches_highway_env(stepped_env):
    """Lanes, ego, neighbours, actions and safety all read from the real road."""
    env, n_lanes = stepped_env
    u = env.unwrapped
    road, ego = u.road, u.vehicle
    scene = Scene.from_env(env)
    assert Scene.from_env(u) == scene
    frm, to, ego_id = ego.lane_index
    assert len(road.network.graph[frm][to]) == n_lanes
    assert [lv.index for lv in scene.lanes] == list(range(n_lanes))
    assert scene.ego.lane == ego_id
    assert scene.ego.x == pytest.approx(float(ego.position[0]))
    assert scene.ego.speed == pytest.approx(float(ego.speed))
    assert scene.crashed == bool(ego.crashed)
    seen = 0  # neighbours in view, each checked against the road
    for lv in scene.lanes:
        lane_index = (frm, to, lv.index)
        lane = road.network.get_lane(lane_index)
        s_ego = lane.local_coordinates(ego.position)[0]
        front, rear = _nearest(road, ego, lane)
        for got, vehicle in ((lv.ahead, front), (lv.behind, rear)):
            if vehicle is None:
                assert got is None
                continue
            gap = abs(lane.local_coordinates(vehicle.position)[0] - s_ego)
            if gap > 200.0:
                assert got is None, f"lane {lv.index}: {gap:.1f} m is beyond the view range"
                continue
            assert got is not None, f"lane {lv.index}: a vehicle {gap:.1f} m away is missing"
            assert got.id == f"veh{_index(road, vehicle)}"
            assert got.distance == pytest.approx(gap, abs=1e-3)
            assert got.speed == pytest.approx(float(vehicle.speed), abs=1e-3)
            seen += 1
    names = [u.action_type.actions[a] for a in sorted(u.get_available_actions())]
    assert list(scene.available_actions) == names
    assert scene.safety == expected_safety(scene)
    assert seen >= 1, "every case has traffic in view"


def test_to_dict_schema_and_round_trip(stepped_env):
    """The JSON form has exactly the documented keys and reads back to the same scene."""
    env, n_lanes = stepped_env
    scene = Scene.from_env(env)
    d = json.loads(json.dumps(scene.to_dict()))
    assert set(d) == {"ego", "lanes", "safety", "available_actions"}
    assert set(d["ego"]) == {"lane", "x", "speed"}
    assert set(d["safety"]) == {"lane_left", "lane_right", "accelerate", "keep_speed",
                                "decelerate"}
    assert len(d["lanes"]) == n_lanes
    for lv in d["lanes"]:
        assert set(lv) == {"index", "ahead", "behind"}
        for nb in (lv["ahead"], lv["behind"]):
            assert nb is None or set(nb) == {"id", "distance", "speed"}
    assert d["available_actions"] == list(scene.available_actions)
    back = Scene.from_dict(d)
    assert back.lanes == scene.lanes and back.ego == scene.ego and back.safety == scene.safety
    if not scene.crashed:
        assert back == scene


def test_round_trip_of_crashed_scene():
    """highway-fast-v0, 2 lanes, seed 0: the ego has crashed after 3 IDLE steps."""
    env = make_raw_env("highway-fast-v0", {"lanes_count": 2})
    env.reset(seed=0)
    for _ in range(3):
        env.step(1)
    scene = Scene.from_env(env)
    env.close()
    assert scene.crashed
    assert Scene.from_dict(scene.to_dict()) == scene


def test_view_range_boundary():
    """A neighbour 199.5 m away is reported, one 200.5 m away is not (highway-env sees both)."""
    env = make_raw_env("highway-fast-v0", {"lanes_count": 2})
    env.reset(seed=3)
    u = env.unwrapped
    road, ego = u.road, u.vehicle
    net = road.network
    own = ego.lane_index
    other = (own[0], own[1], 1 - own[2])
    lane, lane_o = net.get_lane(own), net.get_lane(other)
    ego.position = lane.position(1000.0, 0.0)
    a, b, c, d = road.vehicles[1:5]
    road.vehicles = [ego, a, b, c, d]
    a.position = lane.position(1000.0 + 199.5, 0.0)
    b.position = lane.position(1000.0 - 200.5, 0.0)
    s_o = lane_o.local_coordinates(ego.position)[0]
    c.position = lane_o.position(s_o + 200.5, 0.0)
    d.position = lane_o.position(s_o - 199.5, 0.0)
    assert road.neighbour_vehicles(ego, own) == (a, b)
    assert road.neighbour_vehicles(ego, other) == (c, d)
    scene = Scene.from_env(env)
    env.close()
    mine, theirs = scene.lanes[own[2]], scene.lanes[other[2]]
    assert mine.ahead == Neighbour("veh1", 199.5, round(float(a.speed), 3))
    assert mine.behind is None
    assert theirs.ahead is None
    assert theirs.behind == Neighbour("veh4", 199.5, round(float(d.speed), 3))


# (rule, ego speed, other speed, threshold distance): safe just above, unsafe at and below
THRESHOLDS = [
    ("accelerate", 25.0, 20.0, 2 * L + 5 * (25 + 4 - 20)),
    ("accelerate", 30.0, 30.0, 2 * L + 5 * 4),
    ("accelerate", 22.0, 25.0, 2 * L + 5 * 1),
    ("keep", 25.0, 20.0, 2 * L + 5 * 5),
    ("keep", 30.0, 22.0, 2 * L + 5 * 8),
    ("keep", 25.0, 25.0, 2 * L),
    ("decelerate", 25.0, 20.0, L + 3 * 2),
    ("decelerate", 30.0, 15.0, L + 3 * 12),
    ("decelerate", 25.0, 22.0, L),
    ("change_ahead", 25.0, 20.0, L + 3 * 5),
    ("change_ahead", 25.0, 25.0, L),
    ("change_behind", 25.0, 30.0, L + 3 * 5),
    ("change_behind", 20.0, 28.0, L + 3 * 8),
]


def _rule(rule: str, ego_speed: float, nb: Neighbour | None, h: Headways = Headways()):
    if rule == "accelerate":
        return accelerate_safe(ego_speed, nb, h)
    if rule == "keep":
        return keep_speed_safe(ego_speed, nb, h)
    if rule == "decelerate":
        return decelerate_safe(ego_speed, nb, h)
    target = LaneView(1, nb, None) if rule == "change_ahead" else LaneView(1, None, nb)
    return lane_change_safe(ego_speed, target, h)


@pytest.mark.parametrize(("offset", "safe"), [(1e-3, True), (0.0, False), (-1e-3, False)],
                         ids=["inside", "at", "outside"])
@pytest.mark.parametrize(("rule", "v_ego", "v_other", "threshold"), THRESHOLDS)
def test_rule_boundary(rule, v_ego, v_other, threshold, offset, safe):
    """Each rule flips exactly at its headway threshold (strict inequality)."""
    nb = Neighbour("veh1", threshold + offset, v_other)
    assert _rule(rule, v_ego, nb) is safe


@pytest.mark.parametrize("rule", ["accelerate", "keep", "decelerate", "change_ahead"])
def test_no_vehicle_is_safe(rule):
    assert _rule(rule, 30.0, None) is True


def test_lane_change_needs_both_neighbours_safe():
    far_ahead = Neighbour("veh1", 100.0, 25.0)
    close_behind = Neighbour("veh2", 6.0, 30.0)
    far_behind = Neighbour("veh3", 100.0, 30.0)
    assert lane_change_safe(25.0, LaneView(0, far_ahead, close_behind)) is False
    assert lane_change_safe(25.0, LaneView(0, far_ahead, far_behind)) is True
    assert lane_change_safe(25.0, LaneView(0, None, None)) is True
    assert lane_change_safe(25.0, None) is None


@pytest.mark.parametrize(("rule", "field", "value", "threshold"), [
    ("accelerate", "accelerate", 7.0, 2 * L + 7 * 9),
    ("accelerate", "accel_delta", 2.0, 2 * L + 5 * 7),
    ("keep", "keep_speed", 6.0, 2 * L + 6 * 5),
    ("decelerate", "decelerate", 4.0, L + 4 * 2),
    ("decelerate", "decel_delta", 1.0, L + 3 * 4),
    ("change_ahead", "lane_change", 4.5, L + 4.5 * 5),
])
def test_custom_headways_move_the_threshold(rule, field, value, threshold):
    """With ego 25 m/s and the other at 20 m/s, the rule uses the given headway."""
    h = Headways(**{field: value})
    assert _rule(rule, 25.0, Neighbour("veh1", threshold + 1e-3, 20.0), h) is True
    assert _rule(rule, 25.0, Neighbour("veh1", threshold - 1e-3, 20.0), h) is False


DANGER = {"ahead": (6.0, 10.0)}  # unsafe for every rule at 25 m/s


@pytest.mark.parametrize(("n_lanes", "ego_lane", "danger_lane", "left", "right"), [
    (3, 1, 0, False, True),
    (3, 1, 2, True, False),
    (3, 0, 1, None, False),
    (3, 2, 1, False, None),
    (3, 0, None, None, True),
    (3, 2, None, True, None),
    (1, 0, None, None, None),
    (2, 1, 0, False, None),
])
def test_assess_lane_changes(scene_factory, n_lanes, ego_lane, danger_lane, left, right):
    """Left is index - 1, right is index + 1; a missing lane is None."""
    vehicles = {} if danger_lane is None else {danger_lane: DANGER}
    scene = scene_factory(ego_lane=ego_lane, n_lanes=n_lanes, vehicles=vehicles)
    assert (scene.safety.lane_left, scene.safety.lane_right) == (left, right)
    assert (scene.safety.accelerate, scene.safety.keep_speed, scene.safety.decelerate) == (
        True, True, True)


def test_assess_uses_only_the_lead_in_the_ego_lane(scene_factory):
    """The car ahead in the ego lane decides; one behind, or ahead in another lane, does not."""
    ahead = scene_factory(ego_lane=1, n_lanes=3, vehicles={1: DANGER})
    assert (ahead.safety.accelerate, ahead.safety.keep_speed, ahead.safety.decelerate) == (
        False, False, False)
    behind = scene_factory(ego_lane=1, n_lanes=3, vehicles={1: {"behind": (6.0, 40.0)}})
    assert behind.safety == Safety(True, True, True, True, True)


def test_safe_actions_maps_flags_to_available_actions(scene_factory):
    scene = scene_factory(ego_lane=1, n_lanes=3, vehicles={0: DANGER, 1: {"ahead": (40.0, 22.0)}})
    s = scene.safety
    assert (s.lane_left, s.lane_right, s.accelerate, s.keep_speed, s.decelerate) == (
        False, True, False, True, True)
    assert safe_actions(scene) == {"LANE_LEFT": False, "IDLE": True, "LANE_RIGHT": True,
                                   "FASTER": False, "SLOWER": True}
    only = dataclasses.replace(scene, available_actions=("IDLE", "FASTER"))
    assert safe_actions(only) == {"IDLE": True, "FASTER": False}
    assert safe_actions(only, dataclasses.replace(s, accelerate=True)) == {
        "IDLE": True, "FASTER": True}
