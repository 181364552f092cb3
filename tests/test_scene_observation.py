"""The scene read from the Kinematics observation (what EnvPool gives) against the scene read
from highway-env's road objects, on fuzzed highway-env states: no EnvPool needed, since
highway-env's Kinematics observation has the same format."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.envs.common.observation import KinematicObservation

from offline_llmrl.actions import ACTION_NAMES
from offline_llmrl.backends import lookahead, rules
from offline_llmrl.env import make_raw_env
from offline_llmrl.fastsim import (
    BEHIND_SEEN,
    SCENE_VEHICLES,
    TARGET_SPEEDS,
    SpeedTracker,
    available_actions,
    ego_lane,
)
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.scene import Scene

RESOLUTION = 0.01  # [m], [m/s]: the observation is float32 of values normalized by 200 and 80


def _fuzz(env, rng: np.random.Generator) -> None:
    """Moves every vehicle to a random nearby state: most centred in a lane, some between
    lanes and turning (changing lane), speeds from 0 to 35 m/s, the ego anywhere."""
    u = env.unwrapped
    road, ego = u.road, u.vehicle
    lanes = u.config["lanes_count"]
    net = road.network
    base = 400.0  # [m]: every vehicle on the road's lanes, which start at x = 0
    for v in road.vehicles:
        lane = int(rng.integers(0, lanes))
        to = int(np.clip(lane + rng.choice([-1, 1]), 0, lanes - 1))
        between = v is not ego and to != lane and rng.random() < 0.25
        # between lanes: on the way from ``lane`` to ``to``, turned towards it
        frac = rng.uniform(0.02, 0.98) if between else 0.0
        y = 4.0 * (lane + frac * (to - lane)) + (0.0 if between else rng.normal(0, 0.2))
        x = base + (rng.normal(0, 60) if v is not ego else 0.0)
        v.position = np.array([x, y])
        v.heading = float(np.sign(to - lane) * rng.uniform(0.03, 0.2)) if between else 0.0
        v.speed = float(rng.uniform(0, 35) if rng.random() < 0.2 else rng.uniform(18, 32))
        v.lane_index = net.get_closest_lane_index(v.position, v.heading)
        v.lane = net.get_lane(v.lane_index)
        if hasattr(v, "target_lane_index"):
            v.target_lane_index = (*v.lane_index[:2], to) if between else v.lane_index
    idx = int(rng.integers(0, len(TARGET_SPEEDS)))
    ego.speed_index, ego.target_speed = idx, TARGET_SPEEDS[idx]


def _states(n: int, seed: int = 0):
    """``n`` fuzzed states over lane counts 2-5, from an empty road to dense traffic."""
    rng = np.random.default_rng(seed)
    out = []
    ep = 0
    while len(out) < n:
        lanes = int(rng.integers(2, 6))
        count = int(rng.choice([0, 3, 10, 25, 50]))
        env = make_raw_env("highway-fast-v0", {"lanes_count": lanes, "vehicles_count": count,
                                               "vehicles_density": float(rng.uniform(0.5, 3))})
        env.reset(seed=ep)
        ep += 1
        observer = KinematicObservation(env.unwrapped, vehicles_count=SCENE_VEHICLES)
        for _ in range(10):
            _fuzz(env, rng)
            obs = observer.observe()
            ref = Scene.from_env(env)
            u = env.unwrapped
            seen = Scene.from_observation(obs, lanes, u.vehicle.speed, u.vehicle.crashed,
                                          ref.available_actions, u.vehicle.target_speed,
                                          TARGET_SPEEDS, BEHIND_SEEN)
            # the vehicles the observation holds: highway-env's own choice of rows
            rows = u.road.close_objects_to(u.vehicle, u.PERCEPTION_DISTANCE,
                                           count=SCENE_VEHICLES - 1, see_behind=False)
            ids = {id(v): i for i, v in enumerate(u.road.vehicles)}
            # a vehicle's name in the road's scene -> its name in the observation's (its row)
            out.append(({f"veh{ids[id(v)]}": f"veh{r + 1}" for r, v in enumerate(rows)},
                        obs, ref, seen))
        env.close()
    return out[:n]


@pytest.fixture(scope="module")
def states():
    return _states(1000)


@pytest.mark.slow
def test_neighbours_agree_wherever_the_vehicle_is_observed(states):
    checked = missing = 0
    for observed, obs, ref, seen in states:
        assert seen.ego.lane == ref.ego.lane == ego_lane(obs, len(ref.lanes))
        assert len(seen.lanes) == len(ref.lanes)
        for a, b in zip(ref.lanes, seen.lanes, strict=True):
            for want, got in ((a.ahead, b.ahead), (a.behind, b.behind)):
                if want is None:
                    # nobody there on the road: nobody there in the observation
                    assert got is None
                    continue
                if want.id not in observed:
                    missing += 1
                    continue
                checked += 1
                assert got is not None, (a, b)
                assert abs(got.distance - want.distance) < RESOLUTION
                assert abs(got.speed - want.speed) < RESOLUTION
    print(f"{checked} neighbours in the observation agree; {missing} not in it")
    assert checked > 2500  # the states hold neighbours in every lane count and density
    assert missing < checked  # most neighbours are in the observation


@pytest.mark.slow
def test_lanes_say_how_far_behind_they_were_observed(states):
    _, _, ref, seen = states[0]
    assert all(lv.behind_seen is None for lv in ref.lanes)
    assert all(lv.behind_seen == BEHIND_SEEN for lv in seen.lanes)
    data = seen.to_dict()
    assert data["lanes"][0]["behind_seen_m"] == BEHIND_SEEN
    assert Scene.from_dict(data).lanes[0].behind_seen == BEHIND_SEEN
    assert "behind_seen_m" not in ref.to_dict()["lanes"][0]


@pytest.mark.slow
def test_no_prompt_claims_a_lane_clear_behind_unobserved(states):
    empty = next(s for _, _, _, s in states if all(lv.behind is None for lv in s.lanes))
    for name in ("default", "adapter-default", "adapter-lookahead-default"):
        text = PromptTemplate.load(name).render(empty, None).messages[-1]["content"]
        assert "no car behind" not in text
        assert "There is no car driving" not in text or name != "default"
        assert "10 m behind" in text


@pytest.mark.slow
def test_changing_lane_neighbours_are_marked(states):
    """A neighbour changing lane (moving sideways) is marked with the lane it moves to."""
    marked = total = 0
    for observed, _, ref, seen in states:
        for vid, to in ref.extra["merging"].items():
            if vid in observed:
                total += 1
                marked += seen.extra["merging"].get(observed[vid]) == to
    print(f"{marked} of {total} observed neighbours changing lane marked")
    assert total > 100
    assert marked / total > 0.9


@pytest.mark.slow
def test_teachers_pick_the_same_action(states):
    same_rules = same_look = 0
    for _, _, ref, seen in states:
        same_rules += rules.rank(ref)[0] == rules.rank(seen)[0]
        same_look += lookahead.rank(ref)[0] == lookahead.rank(seen)[0]
    n = len(states)
    print(f"rules {same_rules / n:.3f}, look-ahead {same_look / n:.3f} on {n} states")
    assert same_rules / n >= 0.95
    assert same_look / n >= 0.95


@pytest.mark.slow
def test_available_actions_and_target_speed_follow_the_actions():
    """The tracked speed index gives highway-env's available actions, step by step."""
    rng = np.random.default_rng(1)
    env = make_raw_env("highway-fast-v0", {"lanes_count": 4})
    for ep in range(4):
        env.reset(seed=ep)
        u = env.unwrapped
        tracker = SpeedTracker()
        tracker.reset(u.vehicle.speed)
        for _ in range(30):
            lane = u.vehicle.lane_index[2]
            assert tracker.index == u.vehicle.speed_index
            assert tracker.target_speed == u.vehicle.target_speed
            assert available_actions(lane, 4, tracker.index) == sorted(u.get_available_actions())
            a = int(rng.integers(0, 5))
            speed = u.vehicle.speed
            _, _, term, trunc, _ = env.step(a)
            tracker.act(ACTION_NAMES[a], speed)
            if term or trunc:
                break
    env.close()
