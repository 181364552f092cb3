"""Junctions read from highway-env's own road: the ego's route through a roundabout or an
intersection, the traffic whose path meets the ego's outside its lanes, and the rules and
projection that give way to it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from offline_llmrl.actions import env_action_index
from offline_llmrl.env import make_raw_env
from offline_llmrl.fastsim import envpool_available, make_envpool_env
from offline_llmrl.junction import (
    MEET,
    MEET_ACROSS,
    PATH_RANGE,
    PATH_STEP,
    Crossing,
    _segments,
    path,
    success,
)
from offline_llmrl.projection import project, rank_projections
from offline_llmrl.prompts import describe, describe_compact, describe_lookahead
from offline_llmrl.scene import (
    DEFAULT_HEADWAYS,
    Ego,
    LaneView,
    Safety,
    Scene,
    assess,
    crossing_clear,
)


def _live_states(env_id: str, seeds: int, steps: int):
    """Like ``_states``, but each check runs while the env is at that state."""
    env = make_raw_env(env_id, {})
    index = env_action_index(env)
    rng = np.random.default_rng(1)
    for seed in range(seeds):
        env.reset(seed=seed)
        for _ in range(steps):
            yield Scene.from_env(env), env.unwrapped
            _, _, term, trunc, _ = env.step(index[("IDLE", "SLOWER", "FASTER")[rng.integers(3)]])
            if term or trunc:
                break
    env.close()


@pytest.mark.parametrize("destination,exit_number,turn", [
    ("exs", 1, "right"), ("nxs", 2, "straight"), ("wxs", 3, "left"), ("sxs", 4, "u-turn")])
def test_the_roundabout_route_names_its_exit_and_turn(destination, exit_number, turn):
    """roundabout-v0's ego enters from the south; its exits, counted anticlockwise from there,
    lead east, north, west and back south. The entry is where the ring starts (node "se")."""
    env = make_raw_env("roundabout-v0", {})
    env.reset(seed=0)
    u = env.unwrapped
    u.vehicle.plan_route_to(destination)
    scene = Scene.from_env(env)
    net, ego = u.road.network, u.vehicle
    lane = net.get_lane(ego.lane_index)
    to_ring = lane.length - lane.local_coordinates(ego.position)[0] + net.get_lane(
        ("ses", "se", 0)).length
    r = scene.route
    assert (r.junction, r.exit_number, r.turn, r.give_way) == ("roundabout", exit_number,
                                                               turn, True)
    assert r.enter_in == pytest.approx(to_ring, abs=1e-2)
    assert r.leave_in > r.enter_in
    assert f"take exit {exit_number}" in describe(scene)
    assert scene.to_dict()["route"]["exit_number"] == exit_number
    env.close()


@pytest.mark.parametrize("destination,turn", [("o1", "left"), ("o2", "straight"),
                                               ("o3", "right")])
def test_the_intersection_route_turns_as_highway_env_names_its_lanes(destination, turn):
    """intersection-v0 builds ir0->il1 as its left turn, ir0->il3 as its right turn; the ego
    comes from the south on a road of priority 1 against the horizontal road's 3."""
    env = make_raw_env("intersection-v0", {})
    env.reset(seed=0)
    u = env.unwrapped
    u.vehicle.plan_route_to(destination)
    scene = Scene.from_env(env)
    lane = u.road.network.get_lane(u.vehicle.lane_index)
    r = scene.route
    assert (r.junction, r.turn, r.exit_number, r.give_way) == ("intersection", turn, None, True)
    assert r.enter_in == pytest.approx(lane.length - lane.local_coordinates(
        u.vehicle.position)[0], abs=1e-2)
    assert "exit_number" not in scene.to_dict()["route"]
    env.close()


# seed 311's actions as the conservative look-ahead chose them once: at the tenth step the
# ego stands at the fork with its nearest lane the straight one (then it crashes)
OVERLAP_ACTIONS = "SLOWER FASTER SLOWER IDLE SLOWER IDLE FASTER SLOWER IDLE FASTER FASTER".split()


def test_the_route_keeps_its_turn_where_the_branches_overlap():
    """Where intersection-v0's left turn and straight lane leave the same node, highway-env's
    ``lane_index`` (the nearest lane) can be the straight one while the ego follows its left
    turn (``target_lane_index``): the route still turns left, at every step of the episode
    (read from ``lane_index``, the tenth step said "straight on" and its crossings were the
    straight lane's)."""
    from offline_llmrl.env import episode_steps

    env = make_raw_env("intersection-v0", {})
    index = env_action_index(env)
    turns, overlapped = [], 0
    actions = iter(OVERLAP_ACTIONS)

    def act(obs):
        nonlocal overlapped
        ego = env.unwrapped.vehicle
        scene = Scene.from_env(env)
        if scene.route is not None:
            turns.append(scene.route.turn)
        here, target = ego.lane_index, ego.target_lane_index
        overlapped += here[0] == target[0] and here[1] != target[1]  # two branches, one node
        return index[next(actions, "IDLE")]

    for _ in episode_steps(env, act, 311):
        pass
    env.close()
    assert overlapped >= 1  # the state this test is about occurred
    assert len(turns) >= 10 and set(turns) == {"left"}


def _known(scene: Scene) -> set[str]:
    known = {c.id for c in scene.crossings}
    for lv in scene.lanes:
        known |= {nb.id for nb in (lv.ahead, lv.behind) if nb is not None}
    return known


def _on_route(v) -> bool:
    """highway-env's constant-speed predictor reads the route from its first road: right only
    while that is the vehicle's own road."""
    return bool(v.route) and tuple(v.route[0][:2]) == tuple(v.lane_index[:2])


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["intersection-v0", "roundabout-v0"])
def test_every_car_on_a_collision_course_is_in_the_scene(env_id):
    """Driven by highway-env's own route follower at constant speed for 3 s (its conflict
    check's horizon), every vehicle whose centre comes within 2.5 m of the ego's at the same
    moment is in the scene: a lane's neighbour or a crossing."""
    checked = 0
    times = np.arange(0.25, 3.0, 0.25)
    for scene, u in _live_states(env_id, seeds=8, steps=12):
        ego = u.vehicle
        if not _on_route(ego):
            continue
        try:
            mine = np.asarray(ego.predict_trajectory_constant_speed(times)[0])
        except IndexError:  # highway-env keeps the ring's lane 1 into a one-lane exit
            continue
        for i, v in enumerate(u.road.vehicles):
            if v is ego or not hasattr(v, "route") or not _on_route(v):
                continue
            try:
                theirs = np.asarray(v.predict_trajectory_constant_speed(times)[0])
            except IndexError:  # highway-env keeps the ring's lane 1 into a one-lane exit
                continue
            if np.linalg.norm(mine - theirs, axis=1).min() < MEET:
                checked += 1
                assert f"veh{i}" in _known(scene), (env_id, f"veh{i}", v.lane_index)
    assert checked >= 1


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["intersection-v0", "roundabout-v0"])
def test_every_car_the_ego_hits_was_in_the_scene_a_step_before(env_id):
    """Driving at random through 12 seeded episodes: whoever the ego collides with was in the
    scene of the step before (a lane's neighbour or a crossing), none came unseen."""
    env = make_raw_env(env_id, {})
    index = env_action_index(env)
    rng = np.random.default_rng(2)
    crashes = 0
    for seed in range(12):
        env.reset(seed=seed)
        while True:
            scene = Scene.from_env(env)
            _, _, term, trunc, _ = env.step(index[("IDLE", "FASTER", "FASTER")[rng.integers(3)]])
            u = env.unwrapped
            if u.vehicle.crashed:
                hit = {f"veh{i}" for i, v in enumerate(u.road.vehicles)
                       if v is not u.vehicle and v.crashed}
                assert hit and hit <= _known(scene), (env_id, seed, hit, _known(scene))
                crashes += 1
            if term or trunc:
                break
    env.close()
    assert crashes >= 3


def test_each_crossing_meets_the_ego_where_highway_env_drives_them():
    """intersection-v0 (one lane a road): driven by highway-env's own route follower at
    constant speed, the ego after ``distance`` metres and the crossing car after
    ``their_distance`` are within the meeting margin of each other (and a sampling step)."""
    checked = 0
    for scene, u in _live_states("intersection-v0", seeds=3, steps=10):
        ego = u.vehicle
        by_id = {f"veh{i}": v for i, v in enumerate(u.road.vehicles)}
        for c in scene.crossings:
            v = by_id[c.id]
            if ego.speed < 1.0 or v.speed < 1.0 or not (_on_route(ego) and _on_route(v)):
                continue
            p_ego = ego.predict_trajectory_constant_speed([c.distance / ego.speed])[0][0]
            p_them = v.predict_trajectory_constant_speed([c.their_distance / v.speed])[0][0]
            assert np.linalg.norm(p_ego - p_them) < MEET_ACROSS + 2 * PATH_STEP, c
            checked += 1
    assert checked >= 10


@pytest.mark.parametrize("env_id", ["roundabout-v0", "intersection-v0", "u-turn-v0", "merge-v0"])
def test_a_path_is_its_lanes_own_points_and_headings(env_id):
    """``path`` computes straight and circular lanes' centre lines over whole arrays; every
    point, heading and lane is what highway-env's own ``lane.position`` and ``heading_at``
    give point by point, bit for bit, for every vehicle of seeded states."""
    n = int(np.ceil(PATH_RANGE / PATH_STEP))
    paths = 0
    for _, uenv in _live_states(env_id, seeds=2, steps=4):
        network = uenv.road.network
        for v in uenv.road.vehicles:
            if not hasattr(v, "lane_index"):
                continue
            want = [(network.get_lane(i).position(float(x), 0.0),
                     network.get_lane(i).heading_at(float(x)), i)
                    for i, a, b in _segments(network, v, PATH_RANGE)
                    for x in np.arange(a, b, PATH_STEP)][:n]
            pts, heads, lanes = path(network, v)
            assert np.array_equal(pts, np.asarray([w[0] for w in want], float).reshape(-1, 2))
            assert np.array_equal(heads, np.asarray([w[1] for w in want], float))
            assert lanes == [w[2] for w in want]
            paths += 1
    assert paths >= 8


def test_a_straight_highway_has_no_junction():
    env = make_raw_env("highway-fast-v0", {})
    env.reset(seed=0)
    scene = Scene.from_env(env)
    assert scene.route is None and scene.crossings == ()
    d = scene.to_dict()
    assert "route" not in d and "crossings" not in d
    assert "Crossing" not in describe(scene) and "Route" not in describe_compact(scene)
    env.close()


def _scene(speed: float, *crossings: Crossing) -> Scene:
    ego = Ego(lane=0, x=0.0, speed=speed)
    lanes = (LaneView(0, None, None),)
    return Scene(ego, lanes, assess(ego, lanes, DEFAULT_HEADWAYS, crossings),
                 ("SLOWER", "IDLE", "FASTER"), extra={"target_speeds": (0.0, 4.5, 9.0)},
                 crossings=crossings)


def test_the_rules_give_way_to_a_car_that_reaches_the_point_with_the_ego():
    """The ego at 9 m/s, 18 m from the point (2 s); the other 16 m from it at 8 m/s (2 s)."""
    c = Crossing("veh1", distance=18.0, their_distance=16.0, speed=8.0, gives_way=False)
    s = _scene(9.0, c).safety
    assert (s.accelerate, s.keep_speed) == (False, False)
    assert not crossing_clear(9.0, c)
    # the same car that gives way (the road's rules stop it) is no hazard
    yielding = Crossing("veh1", 18.0, 16.0, 8.0, gives_way=True)
    assert _scene(9.0, yielding).safety == Safety(None, None, True, True, True)
    # one that reaches the point 4 s after the ego is clear
    late = Crossing("veh1", 18.0, 48.0, 8.0, gives_way=False)
    assert crossing_clear(9.0, late)
    # neither within the crossing horizon: nothing decided yet
    assert crossing_clear(9.0, Crossing("veh1", 70.0, 70.0, 8.0, gives_way=False))
    # the ego stopped: keeping speed (standing) is safe
    assert _scene(0.0, c).safety.keep_speed


def test_a_car_ahead_on_the_route_is_followed_with_the_headway_rule():
    near = Crossing("veh2", distance=12.0, their_distance=0.0, speed=2.0, gives_way=False,
                    ahead=True)
    far = Crossing("veh2", distance=70.0, their_distance=0.0, speed=8.0, gives_way=False,
                   ahead=True)
    assert not _scene(9.0, near).safety.keep_speed
    assert _scene(9.0, far).safety.keep_speed
    assert near.to_dict()["ahead"] is True and "ahead" not in Crossing(
        "v", 1.0, 1.0, 1.0, False).to_dict()


def test_the_look_ahead_sees_a_crossing_car_and_brakes_for_it():
    """Both reach the point in 2 s at their speeds: keeping speed touches it, slowing to a
    stop does not; and the look-ahead looks 5 s ahead at a junction."""
    c = Crossing("veh1", distance=18.0, their_distance=16.0, speed=8.0, gives_way=False)
    scene = _scene(9.0, c)
    assert project(scene, "IDLE").crashes and project(scene, "FASTER").crashes
    best = rank_projections(scene)[0]
    assert best.action == "SLOWER" and not best.crashes
    assert "Actions, 5 s ahead:" in describe_lookahead(scene)
    # the same car giving way: nothing to brake for
    free = _scene(9.0, Crossing("veh1", 18.0, 16.0, 8.0, gives_way=True))
    assert not project(free, "IDLE").crashes
    assert rank_projections(free)[0].action in ("IDLE", "FASTER")  # 9 m/s: the top speed


def test_the_texts_name_the_route_and_the_crossing_traffic():
    env = make_raw_env("roundabout-v0", {})
    env.reset(seed=1)
    scene = Scene.from_env(env)
    env.close()
    text = describe(scene)
    assert "Route:\n- roundabout in 19.5 m: take exit 2 (straight on)" in text
    assert "give way to vehicles in the roundabout" in text
    first = scene.crossings[0]
    assert (f"- {first.id}'s path meets ego car's path {first.distance:.1f} m ahead; "
            f"{first.id} is {first.their_distance:.1f} m from that point") in text
    compact = describe_compact(scene)
    assert "Route: roundabout in under 20 m: take exit 2 (straight on)" in compact
    assert "Crossing: a car meets your path" in compact
    back = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert back == scene and describe(back) == text


@pytest.mark.parametrize("env_id,road,won", [
    ("roundabout-v0", ("nx", "nxs", 0), True), ("roundabout-v0", ("nxs", "nxr", 0), True),
    ("roundabout-v0", ("ee", "nx", 0), False), ("roundabout-v0", ("ser", "ses", 0), False),
    ("merge-v0", ("c", "d", 1), True), ("merge-v0", ("b", "c", 1), False)])
def test_success_is_the_scenarios_own(env_id, road, won):
    """Left the roundabout by an exit (or on the road after it), not still on the ring or its
    approach; past the merge's ramp end. A crash is never a success; the highway has none."""
    env = make_raw_env(env_id, {})
    env.reset(seed=0)
    ego = env.unwrapped.vehicle
    ego.lane_index = road
    assert success(env.unwrapped) is won
    ego.crashed = True
    assert success(env.unwrapped) is False
    env.close()
    highway = make_raw_env("highway-fast-v0", {})
    highway.reset(seed=0)
    assert success(highway.unwrapped) is None
    highway.close()


def test_the_intersection_is_crossed_as_highway_env_says():
    env = make_raw_env("intersection-v0", {})
    env.reset(seed=0)
    u = env.unwrapped
    lane = u.road.network.get_lane(("il1", "o1", 0))
    u.vehicle.lane_index, u.vehicle.lane = ("il1", "o1", 0), lane
    u.vehicle.position = lane.position(30.0, 0.0)
    assert u.has_arrived(u.vehicle) and success(u) is True
    u.vehicle.position = lane.position(10.0, 0.0)
    assert success(u) is False
    env.close()


def test_the_evaluation_reports_a_scenarios_success_and_the_highway_none():
    from offline_llmrl.evaluation import evaluate_policy

    env = make_raw_env("roundabout-v0", {})
    idle = env_action_index(env)["IDLE"]
    res = evaluate_policy(lambda obs: idle, env, episodes=2, seed=10_000)
    env.close()
    assert 0.0 <= res["success_rate"] <= 1.0
    assert [r["success"] for r in res["per_episode"]] == [
        r["success"] for r in res["per_episode"] if isinstance(r["success"], bool)]
    assert res["success_rate"] == sum(r["success"] for r in res["per_episode"]) / 2
    highway = make_raw_env("highway-fast-v0", {"duration": 3})
    res = evaluate_policy(lambda obs: 1, highway, episodes=1, seed=10_000)
    highway.close()
    assert "success_rate" not in res and "success" not in res["per_episode"][0]


@pytest.mark.skipif(not envpool_available(), reason="envpool is not installed")
def test_an_evaluation_on_envpool_has_no_scenario_success():
    """EnvPool's ports have no road graph to judge a scenario by: no success, and no error."""
    from offline_llmrl.evaluation import evaluate_policy

    env = make_envpool_env("highway-fast-v0", {"duration": 3})
    assert success(env.unwrapped) is None
    res = evaluate_policy(lambda obs: 1, env, episodes=1, seed=10_000)
    env.close()
    assert res["episodes"] == 1 and "success_rate" not in res


def _plain(x, path="scene"):
    """Only what json writes as it reads it back: no numpy scalar anywhere."""
    if isinstance(x, dict):
        for k, v in x.items():
            _plain(v, f"{path}.{k}")
    elif isinstance(x, list | tuple):
        for i, v in enumerate(x):
            _plain(v, f"{path}[{i}]")
    else:
        assert x is None or type(x) in (bool, int, float, str), (path, type(x))


def test_a_roundabout_scene_holds_plain_numbers_that_json_writes():
    """``describe --json`` and a fine-tune's work folder write scenes as JSON: on the roundabout
    a neighbour's distance came out as a numpy float (the ego's position along a ring lane is
    one), which json refuses to write."""
    import json

    from offline_llmrl.finetune.data import collect_states

    scenes = collect_states(40, seed=2005, env_id="roundabout-v0")
    for s in scenes:
        _plain(s.to_dict())
        assert Scene.from_dict(json.loads(json.dumps(s.to_dict()))) == s
