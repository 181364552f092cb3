"""Lanes that end (merge-v0's ramp) and lanes that leave the road (exit-v0's exit), read from
highway-env's own road network, and the rules and projection that treat an end as a standing
car."""

from __future__ import annotations

import json

import pytest

from offline_llmrl.actions import ACTION_INDEX
from offline_llmrl.env import make_raw_env
from offline_llmrl.projection import rank_projections
from offline_llmrl.prompts import describe, describe_compact
from offline_llmrl.scene import DEFAULT_HEADWAYS, Ego, LaneView, Scene, assess

L = 5.0


def _states(env_id: str, seeds: int = 3, steps: int = 20):
    """Seeded states, each with the env's ego lane index and position."""
    env = make_raw_env(env_id, {})
    out = []
    for seed in range(seeds):
        env.reset(seed=seed)
        for i in range(steps):
            ego = env.unwrapped.vehicle
            out.append((Scene.from_env(env), env.unwrapped.road.network, ego.lane_index,
                        ego.position.copy()))
            # mostly left, the lane that goes on: the ego reaches the ramp's segment
            _, _, term, trunc, _ = env.step(ACTION_INDEX["LANE_LEFT" if i % 3 else "IDLE"])
            if term or trunc:
                break
    env.close()
    return out


@pytest.fixture(scope="module")
def merge_states():
    return _states("merge-v0")


@pytest.fixture(scope="module")
def exit_states():
    return _states("exit-v0", seeds=2, steps=16)


def test_the_merge_ramp_ends_where_highway_env_ends_it(merge_states):
    """On segment b->c the ramp is lane 2 and ends at c (the next segment has 2 lanes); the
    main lanes go on to the road's own end, which is no lane ending."""
    checked = 0
    for scene, net, (a, b, _), pos in merge_states:
        for lv in scene.lanes:
            assert lv.exit_in is None
            if (a, b) == ("b", "c") and lv.index == 2:
                ramp = net.get_lane(("b", "c", 2))
                want = ramp.length - ramp.local_coordinates(pos)[0]
                assert lv.ends_in == pytest.approx(want, abs=1e-2)
                assert f"lane_2 ends {lv.ends_in:.1f} m in front of ego car" in describe(scene)
                assert scene.to_dict()["lanes"][2]["ends_in_m"] == lv.ends_in
                checked += 1
            elif lv.index < 2:
                assert lv.ends_in is None  # the main lanes: the road's end is not a lane end
    assert checked >= 2


def test_the_exit_lane_turns_off_the_road(exit_states):
    checked = 0
    for scene, _, _, _ in exit_states:
        for lv in scene.lanes:
            assert lv.ends_in is None  # exit-v0's lanes end nowhere; one leaves the road
            if lv.exit_in is not None:
                checked += 1
                assert lv.index == max(x.index for x in scene.lanes)  # the rightmost lane
                assert scene.to_dict()["lanes"][lv.index]["exit_in_m"] == lv.exit_in
                assert (f"lane_{lv.index} turns off the road (an exit) {lv.exit_in:.1f} m"
                        in describe(scene))
                assert Scene.from_dict(json.loads(json.dumps(scene.to_dict()))) == scene
    assert checked >= 2


def _scene(ends_in: float | None, own: bool = False) -> Scene:
    ego = Ego(lane=1, x=0.0, speed=25.0)
    lanes = (LaneView(0, None, None), LaneView(1, None, None, ends_in=ends_in if own else None),
             LaneView(2, None, None, ends_in=None if own else ends_in))
    return Scene(ego, lanes, assess(ego, lanes, DEFAULT_HEADWAYS),
                 ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER"))


def test_a_lane_end_is_a_standing_car_to_the_rules_and_the_look_ahead():
    # 30 m to the end at 25 m/s: 3 s of headway needs 75 m
    assert _scene(30.0).safety.lane_right is False
    assert _scene(100.0).safety.lane_right is True
    assert _scene(None).safety.lane_right is True
    own = _scene(30.0, own=True)
    assert not own.safety.keep_speed and not own.safety.accelerate
    assert own.safety.lane_left and own.safety.lane_right
    ranked = {p.action: p for p in rank_projections(own)}
    assert ranked["IDLE"].crash_s is not None and ranked["FASTER"].crash_s is not None
    assert rank_projections(own)[0].action in ("LANE_LEFT", "LANE_RIGHT")
    assert "Right lane: lane ends in 20-40 m; no car ahead" in describe_compact(_scene(30.0))


def test_a_straight_highway_has_no_lane_ends():
    env = make_raw_env("highway-fast-v0", {})
    env.reset(seed=1)
    d = json.dumps(Scene.from_env(env).to_dict())
    env.close()
    assert "ends_in" not in d and "exit_in" not in d
