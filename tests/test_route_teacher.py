"""The route-aware teachers: on exit-v0 the look-ahead steers for the exit lane, on the
roundabout and the intersection it keeps the route's exit within reach of the episode's time,
on merge-v0 it leaves the ending lane; never a projected crash above a clear action; and on the
straight highway every ranking and every scene text as before the route was known (recorded in
``tests/data/highway_rankings.txt`` before the change: ``python tests/test_route_teacher.py``
rewrites it)."""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from offline_llmrl.actions import env_action_index
from offline_llmrl.backends.lookahead import rank as lookahead_rank
from offline_llmrl.backends.rules import rank as rules_rank
from offline_llmrl.env import episode_steps, make_raw_env
from offline_llmrl.junction import ON_EXIT, Goal, success
from offline_llmrl.projection import (
    GIVES_UP,
    KEEPS,
    STYLE_HORIZONS,
    project,
    rank_projections,
    route_cost,
)
from offline_llmrl.prompts import ROUTE_RULE, describe, describe_compact, describe_lookahead
from offline_llmrl.scene import STYLE_HEADWAYS, Scene, describe_goal, safe_actions
from tests.conftest import build_scene, read_lookahead_text

RECORDED = Path(__file__).parent / "data" / "highway_rankings.txt"
STYLES = ("default", "conservative", "aggressive")
LETTER = {"LANE_LEFT": "L", "IDLE": "I", "LANE_RIGHT": "R", "FASTER": "F", "SLOWER": "S"}


def highway_scenes(seeds: range = range(16), steps: int = 40) -> list[Scene]:
    """Seeded highway-fast-v0 states at three densities, driven mostly by the look-ahead's
    first answer and now and then by a random one (so that lanes change and gaps close)."""
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        env = make_raw_env("highway-fast-v0", {"vehicles_density": 1.0 + 0.5 * (seed % 3)})
        index = env_action_index(env)
        env.reset(seed=1000 + seed)
        for _ in range(steps):
            scene = Scene.from_env(env)
            out.append(scene)
            a = (lookahead_rank(scene)[0] if rng.random() < 0.85
                 else scene.available_actions[int(rng.integers(len(scene.available_actions)))])
            _, _, term, trunc, _ = env.step(index[a])
            if term or trunc:
                break
        env.close()
    return out


def fingerprint(scene: Scene) -> str:
    """The rules' and the look-ahead's rankings in every style, and a hash of every text the
    scene renders to (the paper's, the compact in every style, the look-ahead's, the JSON)."""
    texts = [describe(scene), json.dumps(scene.to_dict(), sort_keys=True)]
    texts += [describe_compact(scene, STYLE_HEADWAYS[s]) for s in STYLES]
    texts += [describe_lookahead(scene, STYLE_HORIZONS[s]) for s in STYLES]
    ranks = [rules_rank(scene, STYLE_HEADWAYS[s]) for s in STYLES]
    ranks += [lookahead_rank(scene, STYLE_HORIZONS[s]) for s in STYLES]
    digest = hashlib.sha256("\x00".join(texts).encode()).hexdigest()[:16]
    return " ".join("".join(LETTER[a] for a in r) for r in ranks) + " " + digest


def test_the_straight_highway_ranks_and_reads_as_before():
    want = RECORDED.read_text().split("\n")[1:-1]
    got = [fingerprint(s) for s in highway_scenes()]
    assert len(got) == len(want)
    diff = [i for i, (g, w) in enumerate(zip(got, want, strict=True)) if g != w]
    assert not diff, f"{len(diff)} states differ, first {diff[0]}: {got[diff[0]]} != {want[diff[0]]}"



def _drive(env_id: str, seed: int, route: bool = True) -> tuple[bool, bool]:
    """One seeded episode driven by the look-ahead's first answer: (success, crashed)."""
    env = make_raw_env(env_id)
    index = env_action_index(env)
    try:
        for _ in episode_steps(env, lambda _o: index[lookahead_rank(Scene.from_env(env),
                                                                    route=route)[0]], seed):
            pass
        return bool(success(env.unwrapped)), bool(env.unwrapped.vehicle.crashed)
    finally:
        env.close()


def _exit_scene(right_lane: dict | None = None, within: float = 70.0, lanes: int = 1):
    """Ego in lane 4 of 6 at 24 m/s, the exit lane (lane 5) beside it, turning off in
    ``within`` metres; nobody around unless ``right_lane`` says so."""
    scene = build_scene(ego_lane=4, speed=24.0, n_lanes=6,
                        vehicles={5: right_lane} if right_lane else None)
    goal = Goal("exit", 0.0, lanes=lanes, side="right", lanes_within=within, time_left=6.0)
    return replace(scene, extra={"target_speeds": (18.0, 24.0, 30.0), "target_speed": 24.0},
                   goal=goal)


def test_near_the_exit_with_a_clear_right_lane_both_teachers_move_right():
    scene = _exit_scene()
    assert lookahead_rank(scene)[0] == "LANE_RIGHT"
    assert rules_rank(scene)[0] == "LANE_RIGHT"
    # without the route, nothing steers there: the lane the ego is in is free
    assert lookahead_rank(scene, route=False)[0] != "LANE_RIGHT"
    assert rules_rank(scene, route=False)[0] != "LANE_RIGHT"
    assert route_cost(scene, "LANE_RIGHT") == KEEPS
    assert route_cost(scene, "IDLE") != KEEPS


def test_far_from_the_exit_the_route_changes_only_lane_changes_away_from_it():
    """With the exit far, every action keeps it within reach: the first answer is the plain
    teacher's; a lane change away from the exit's side only moves behind the others."""
    scene = _exit_scene(within=2000.0)
    assert {route_cost(scene, a) for a in scene.available_actions} == {KEEPS}
    for rank, plain in ((lookahead_rank(scene), lookahead_rank(scene, route=False)),
                        (rules_rank(scene), rules_rank(scene, route=False))):
        assert rank[0] == plain[0]
        assert [a for a in rank if a != "LANE_LEFT"] == [a for a in plain if a != "LANE_LEFT"]
        assert rank[-1] == "LANE_LEFT"


def test_a_car_beside_in_the_exit_lane_keeps_the_ego_out_of_it():
    """Safety first: the lane change would hit the car beside; however late the exit."""
    scene = _exit_scene(right_lane={"ahead": (2.0, 24.0)}, within=30.0)
    assert project(scene, "LANE_RIGHT").crashes
    assert lookahead_rank(scene)[0] != "LANE_RIGHT"
    assert rules_rank(scene)[-1] == "LANE_RIGHT" or not safe_actions(scene)["LANE_RIGHT"]
    assert rules_rank(scene)[0] != "LANE_RIGHT"


def test_the_exit_taken_is_kept():
    scene = replace(_exit_scene(), goal=Goal("exit", 0.0, side="right", time_left=4.0))
    assert route_cost(scene, "LANE_LEFT") == GIVES_UP
    assert lookahead_rank(scene)[-1] == "LANE_LEFT"


def _scenario_states(env_id: str, seeds: range, check=None) -> list[Scene]:
    """The scenes of seeded episodes driven by the route-aware look-ahead; ``check(scene,
    uenv)`` runs at each while the env is in that state."""
    env = make_raw_env(env_id)
    index = env_action_index(env)
    out = []
    try:
        for seed in seeds:
            env.reset(seed=seed)
            done = False
            while not done:
                scene = Scene.from_env(env)
                out.append(scene)
                if check is not None:
                    check(scene, env.unwrapped)
                _, _, term, trunc, _ = env.step(index[lookahead_rank(scene)[0]])
                done = term or trunc
    finally:
        env.close()
    return out


def test_exit_v0_goal_is_read_from_its_road():
    """exit-v0: 6 lanes to x = 400, a seventh (the exit lane, index 6) to x = 500 where it
    turns off the road; the ego starts in lane 0."""
    env = make_raw_env("exit-v0")
    env.reset(seed=3)
    x = float(env.unwrapped.vehicle.position[0])
    g = Scene.from_env(env).goal
    env.close()
    assert (g.kind, g.lanes, g.side) == ("exit", 6, "right")
    assert g.opens_in == pytest.approx(400 - x, abs=1e-2)
    assert g.distance == g.opens_in
    assert g.lanes_within == pytest.approx(500 - x, abs=1e-2)
    assert g.time_left == 18.0
    text = describe_goal(Scene.from_env(env))
    assert text.startswith("take the exit: 6 lanes to the right, the exit lane begins in")


def test_junction_goals_follow_the_route():
    """The roundabout's goal lies a few metres into the route's exit road, the intersection's
    ``has_arrived``'s 25 m into the road out; both count the episode's time left."""
    env = make_raw_env("roundabout-v0")
    env.reset(seed=0)
    scene = Scene.from_env(env)
    assert scene.goal.kind == "roundabout"
    assert scene.goal.distance == pytest.approx(scene.route.leave_in + ON_EXIT, abs=1e-2)
    assert scene.goal.time_left == 11.0
    env.close()
    env = make_raw_env("intersection-v0")
    env.reset(seed=0)
    scene = Scene.from_env(env)
    assert scene.goal.kind == "intersection"
    assert scene.goal.distance == pytest.approx(scene.route.leave_in + 25.0, abs=1e-2)
    assert scene.goal.time_left == 13.0
    assert Scene.from_dict(json.loads(json.dumps(scene.to_dict()))).goal == scene.goal
    env.close()


@pytest.mark.parametrize("env_id,seed", [("roundabout-v0", 302), ("exit-v0", 300),
                                         ("intersection-v0", 300)])
def test_the_route_reaches_the_goal_where_the_plain_teacher_does_not(env_id, seed):
    """Seeded episodes where the look-ahead without the route waits (at the roundabout's or
    the intersection's entry until the time is up) or stays in its lane (exit-v0), and with it
    leaves the ring, crosses, takes the exit, crashing nowhere."""
    assert _drive(env_id, seed, route=False) == (False, False)
    assert _drive(env_id, seed) == (True, False)


def test_near_its_exit_in_the_ring_with_little_time_left_it_drives_on():
    """roundabout-v0, driven by the route: wherever the ego is in the ring with the exit near
    and the time short, it does not stop (SLOWER ranks below driving on)."""
    checked = 0
    for scene in _scenario_states("roundabout-v0", range(301, 303)):
        g = scene.goal
        if scene.route is None or scene.route.enter_in is not None or g.distance <= 0:
            continue
        if g.distance > 30 or g.time_left > 4:
            continue
        order = lookahead_rank(scene)
        if "SLOWER" in order and not project(scene, order[0]).crashes:
            assert order.index("SLOWER") > 0, (order, g)
            checked += 1
    assert checked


@pytest.mark.parametrize("env_id", ["merge-v0", "roundabout-v0", "exit-v0", "intersection-v0"])
def test_never_a_projected_crash_above_a_clear_action(env_id):
    """On seeded scenario states: the route may lift a tight action over a clear one, never a
    projected crash; the rules never put an unsafe action above a safe one."""
    pairs = 0
    for scene in _scenario_states(env_id, range(300, 302)):
        level = {p.action: p.level for p in rank_projections(scene)}
        order = lookahead_rank(scene)
        for i, a in enumerate(order):
            for b in order[i + 1:]:
                assert not (level[a] == 3 and level[b] == 0), (order, level, scene.goal)
                pairs += level[b] == 3
        safe = safe_actions(scene)
        ranked = rules_rank(scene)
        flags = [safe[a] for a in ranked]
        assert flags == sorted(flags, reverse=True), (ranked, safe)
    assert pairs, "no state had a crash-projected action"


def test_merge_ramp_traffic_counts_in_the_lane_it_joins():
    """merge-v0, seed 301: the car on the ramp, ahead of the ego, is the car ahead in lane 1
    (the lane it merges into) before it reaches the ego's road; driving by the look-ahead the
    ego then lets it in instead of running into it as it merges (as the look-ahead did when
    the ramp was out of its scene)."""
    seen = []

    def check(scene, u):
        ego = u.vehicle
        for v in u.road.vehicles:
            on_ramp = v.lane_index[:2] in {("j", "k"), ("k", "b")}
            gap = v.position[0] - ego.position[0]
            if on_ramp and ego.lane_index[:2] == ("a", "b") and 5 < gap < 100:
                ahead = scene.lane(1).ahead
                assert ahead is not None and ahead.distance <= gap + 1e-2
                seen.append(ahead.id)

    _scenario_states("merge-v0", range(301, 302), check)
    assert seen
    assert _drive("merge-v0", 301) == (True, False)


def test_the_goal_in_a_line():
    scene = _exit_scene(lanes=2)
    scene = replace(scene, goal=replace(scene.goal, opens_in=120.0, lanes_within=220.0))
    assert describe_goal(scene) == ("take the exit: 2 lanes to the right, the exit lane begins "
                                    "in 120 m and turns off in 220 m; 6 s left")
    assert describe_goal(replace(scene, goal=None)) is None
    assert describe_goal(replace(scene, goal=Goal("roundabout", 42.0, time_left=5.0))) == (
        "leave the roundabout by your exit: 42 m to go; 5 s left")



def test_the_prompts_say_the_goal_and_what_each_action_does_to_it():
    """Every scene format names the goal; the look-ahead text marks the lane change into the
    exit lane on route and staying put late or given up, so a model can read the route."""
    scene = _exit_scene()
    goal = describe_goal(scene, lambda d: f"{d:.1f} m")
    assert f"- {goal}" in describe(scene).split("Goal:", 1)[1]
    assert "Goal: take the exit: you are" not in describe_compact(scene)
    assert "Goal: take the exit:" in describe_compact(scene)
    text = describe_lookahead(scene).splitlines()
    assert text[-1] == ROUTE_RULE  # how the look-ahead ranks them where there is a goal
    last = text[-2]
    assert "LANE_RIGHT (clear, on route)" in last, last
    idle = last.split("IDLE (", 1)[1].split(")", 1)[0]
    assert "late for the goal by" in idle or "gives up the goal" in idle, last
    # no goal: no Goal line and no route mark (the straight highway reads as before)
    plain = replace(scene, goal=None)
    assert "Goal" not in describe(plain) and "Goal" not in describe_compact(plain)
    assert "route" not in describe_lookahead(plain).splitlines()[-1]
    assert ROUTE_RULE not in describe_lookahead(plain)


def seeded_scenes(env_id: str, seeds: range, greedy: float):
    """Each state of seeded ``env_id`` episodes (reset at 500 + seed, at most 40 decisions),
    driven by the look-ahead's choice with probability ``greedy``, else by a random available
    action."""
    env = make_raw_env(env_id)
    index = env_action_index(env)
    try:
        for seed in seeds:
            rng = np.random.default_rng(seed)
            env.reset(seed=500 + seed)
            for _ in range(40):
                scene = Scene.from_env(env)
                yield scene
                a = (lookahead_rank(scene)[0] if rng.random() < greedy else
                     scene.available_actions[int(rng.integers(len(scene.available_actions)))])
                _, _, term, trunc, _ = env.step(index[a])
                if term or trunc:
                    break
    finally:
        env.close()


def test_the_look_ahead_text_carries_its_decision_on_every_scenario():
    """Where the scene has a goal the look-ahead ranks by the route before the mark, which the
    prompts' "How to decide" alone does not say (read by it, about a quarter of these states
    go wrong); the route rule's line says it, so that the text and the rules it states give the
    look-ahead's answer on every state, in every style, as on the straight highway. A model can
    then learn the decision from the text, and a capable one reading it cold can follow it."""
    checked, without_rule = 0, 0
    for env_id in ("exit-v0", "roundabout-v0", "intersection-v0", "merge-v0"):
        for scene in seeded_scenes(env_id, range(3), greedy=0.7):
            for style in STYLES if scene.goal is not None else ():  # past merge's end
                horizon = STYLE_HORIZONS[style]
                text = describe_lookahead(scene, horizon)
                want = rank_projections(scene, horizon)[0].action
                assert read_lookahead_text(text, scene.available_actions) == want, text
                bare = "\n".join(x for x in text.splitlines() if x != ROUTE_RULE)
                without_rule += read_lookahead_text(bare, scene.available_actions) != want
                checked += 1
    assert checked >= 400, checked
    assert without_rule >= checked // 10, (without_rule, checked)  # the line is needed


def test_the_away_mark_decides_where_the_goal_is_out_of_reach():
    """Where the exit is out of reach the route marks say nothing, yet the look-ahead still
    ranks a lane change away from the exit's side after the others: the "away from the goal"
    mark says which that is, and on some seeded exit states it decides (the text without it
    reads as the prompts' order, a lane change before SLOWER)."""
    decided = 0
    for scene in seeded_scenes("exit-v0", range(12), greedy=0.4):
        for style in STYLES:
            horizon = STYLE_HORIZONS[style]
            text = describe_lookahead(scene, horizon)
            want = rank_projections(scene, horizon)[0].action
            assert read_lookahead_text(text, scene.available_actions) == want, text
            bare = text.replace(", away from the goal", "")
            decided += read_lookahead_text(bare, scene.available_actions) != want
    assert decided >= 1


if __name__ == "__main__":
    lines = [fingerprint(s) for s in highway_scenes()]
    RECORDED.write_text("# rules default/conservative/aggressive, look-ahead likewise, "
                        "text hash\n" + "\n".join(lines) + "\n")
    print(len(lines), "states written to", RECORDED, file=sys.stderr)


def test_the_reward_students_route_block_reads_the_look_aheads_route_marks():
    """A look-ahead student sees each action's route cost where the scene has a goal: the
    block says the goal is there, and an action the look-ahead calls late for the goal or
    giving it up is marked so in its features (on exit-v0, states met on the way)."""
    from offline_llmrl.actions import ACTIONS
    from offline_llmrl.probe import rollout_scenes
    from offline_llmrl.projection import GIVES_UP, LATE, route_cost
    from offline_llmrl.prompts import PromptTemplate
    from offline_llmrl.rewards.student import (
        N_FEATURES,
        N_LOOKAHEAD,
        PER_ROUTE,
        feature_spec,
        scene_features,
    )

    look = PromptTemplate.load("adapter-lookahead-conservative")
    marked = 0
    for scene, last in rollout_scenes(60, seed=3, env_id="exit-v0"):
        block = scene_features(scene, last, *feature_spec(look))[N_FEATURES + N_LOOKAHEAD:]
        assert block[0] == (scene.goal is not None)
        for i, a in enumerate(ACTIONS):
            cell = block[1 + i * PER_ROUTE:1 + (i + 1) * PER_ROUTE]
            if scene.goal is None or a not in scene.available_actions:
                assert not cell.any()
                continue
            cost = route_cost(scene, a)
            assert (cell[0], cell[1]) == (float(cost == LATE), float(cost == GIVES_UP))
            marked += cost != 0
    assert marked  # some action on the way to the exit is late for it or gives it up
