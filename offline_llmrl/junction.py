"""Junctions read from highway-env's road: the ego's route through them, and crossing traffic.

The straight highway has no junction, and its scenes have neither (nothing here runs there).
At an intersection or a roundabout a car that matters need not be in any of the ego's lanes:
it crosses the ego's path, or joins it (the ring at the ego's entry). Each vehicle's path is
followed along the road, lane by lane as its route plans it, and where the ego's path and
another's come closer than ``MEET`` the two meet: the ``Crossing`` records how far each has to
that point. Pure: the same road state gives the same route and crossings.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

PATH_RANGE = 80.0  # [m] how far each path is followed (the ego's and every other's)
PATH_STEP = 1.0  # [m] sampling along a path
MEET = 2.5  # [m] paths heading alike (or head-on) closer than this meet: within one lane
# [m] paths at an angle closer than this meet: two 5 x 2 m cars at an angle touch with their
# centres up to 2 half-diagonals (5.4 m) apart; highway-env's own conflict check is as wide
MEET_ACROSS = 4.5
PARALLEL = math.radians(30)  # headings closer than this at the meeting point: one stream
BODY = 5.0  # [m] a vehicle's length: a car that close behind the ego on its path follows it


@dataclass(frozen=True)
class Crossing:
    """A vehicle whose path meets the ego's ahead, outside the ego's lanes."""

    id: str
    distance: float  # [m] along the ego's path to where the paths meet
    their_distance: float  # [m] along its own path to that point
    speed: float  # [m/s]
    gives_way: bool  # the road's rules stop it for the ego (a lower-priority road), no hazard
    # it drives ahead of the ego on the ego's own path, heading alike (beyond the ego's road:
    # in the junction, or on the road after it): a car to follow, not one to cross
    ahead: bool = False

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if not self.ahead:
            del d["ahead"]
        return d


@dataclass(frozen=True)
class Route:
    """Where the ego's route takes it through the next junction."""

    junction: str  # "roundabout" | "intersection"
    turn: str  # "left" | "right" | "straight" | "u-turn": the road it leaves on, against its own
    enter_in: float | None  # [m] to the junction; None: in it
    leave_in: float  # [m] to where the route leaves it
    exit_number: int | None  # a roundabout's exits, counted from the entry: take this one
    give_way: bool  # the ego gives way where it enters (the ring, a road of higher priority)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if d["exit_number"] is None:
            del d["exit_number"]
        return d


def has_junction(network: Any) -> bool:
    """A node where roads branch or meet: a straight highway (one road) has none."""
    graph = network.graph
    into: dict[str, int] = {}
    for _from, nexts in graph.items():
        if len(nexts) > 1:
            return True
        for _to in nexts:
            into[_to] = into.get(_to, 0) + 1
    return any(n > 1 for n in into.values())


def followed_lane(vehicle: Any) -> tuple:
    """The lane the vehicle drives along: its ``lane_index``, except where lanes overlap at a
    fork (a junction's entry, a roundabout's exit): highway-env's ``lane_index`` is the lane
    nearest to the vehicle, which there may be the other branch, while its controller follows
    ``target_lane_index``; where that is another road from the same node, the vehicle drives
    along that one. A lane change (same road, another lane) keeps the lane it is on."""
    here = tuple(vehicle.lane_index)
    target = getattr(vehicle, "target_lane_index", None)
    if target is not None and target[0] == here[0] and target[1] != here[1]:
        return tuple(target)
    return here


def _remaining_route(vehicle: Any) -> list[tuple]:
    """The roads after the vehicle's current one, as its route plans them."""
    route = list(getattr(vehicle, "route", None) or ())
    here = followed_lane(vehicle)[:2]
    for i, step in enumerate(route):
        if tuple(step[:2]) == here:
            return route[i + 1:]
    return route if route and route[0][0] == here[1] else []


def _next_lane_id(network: Any, _from: str, _to: str, k: int, nxt: str, want: int | None,
                  end: np.ndarray) -> int:
    """highway-env's ``next_lane_given_next_road``: the same lane where the lane counts agree,
    else the lane closest to where the last one ended."""
    lanes = network.graph[_to][nxt]
    if want is not None:
        return min(int(want), len(lanes) - 1)
    if len(network.graph[_from][_to]) == len(lanes):
        return min(k, len(lanes) - 1)
    return min(range(len(lanes)), key=lambda i: lanes[i].distance(end))


def _segments(network: Any, vehicle: Any, length: float) -> list[tuple[tuple, float, float]]:
    """``(lane_index, s_from, s_to)`` along the vehicle's path for ``length`` metres: its lane
    from where it is, then the roads of its route (or, without one, the only road onward)."""
    _from, _to, k = followed_lane(vehicle)
    lane = network.get_lane((_from, _to, k))
    s0 = float(lane.local_coordinates(vehicle.position)[0])
    out = [((_from, _to, k), max(s0, 0.0), float(lane.length))]
    total = float(lane.length) - s0
    route = _remaining_route(vehicle)
    while total < length:
        if route:
            step = route.pop(0)
            if step[0] != _to or step[1] not in network.graph.get(_to, {}):
                break
            nxt, want = step[1], step[2]
        else:
            onward = list(network.graph.get(_to, {}))
            if len(onward) != 1:
                break  # the road ends, or branches where no route says which way
            nxt, want = onward[0], None
        end = np.asarray(lane.position(lane.length, 0.0))
        k = _next_lane_id(network, _from, _to, k, nxt, want, end)
        _from, _to = _to, nxt
        lane = network.get_lane((_from, _to, k))
        out.append(((_from, _to, k), 0.0, float(lane.length)))
        total += float(lane.length)
    return out


def _centre_line(lane: Any, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and headings of ``lane``'s centre line at the longitudinal positions ``s``: the
    formulas of highway-env's ``StraightLane`` and ``CircularLane``, over the whole array at
    once (point by point they were most of a junction scene's cost); any other lane (a sine
    or poly lane, a subclass) asks the lane itself, point by point."""
    from highway_env.road.lane import CircularLane, StraightLane

    if type(lane) is StraightLane:
        pts = np.asarray(lane.start, float) + s[:, None] * np.asarray(lane.direction, float)
        return pts, np.full(len(s), float(lane.heading))
    if type(lane) is CircularLane:
        phi = lane.direction * s / lane.radius + lane.start_phase
        pts = np.asarray(lane.center, float) + lane.radius * np.stack(
            [np.cos(phi), np.sin(phi)], axis=1)
        return pts, phi + np.pi / 2 * lane.direction
    pts = np.asarray([lane.position(float(x), 0.0) for x in s], float).reshape(-1, 2)
    return pts, np.asarray([lane.heading_at(float(x)) for x in s], float)


def path(network: Any, vehicle: Any, length: float = PATH_RANGE
         ) -> tuple[np.ndarray, np.ndarray, list[tuple]]:
    """Points every ``PATH_STEP`` metres along the vehicle's path (from where it is), the
    heading at each, and the lane each lies on."""
    n_max = int(math.ceil(length / PATH_STEP))  # the points that make up ``length``
    pts, heads, lanes = [], [], []
    n = 0
    for index, s_from, s_to in _segments(network, vehicle, length):
        s = np.arange(s_from, s_to, PATH_STEP)[: n_max - n]
        if not len(s):
            continue
        p, h = _centre_line(network.get_lane(index), s)
        pts.append(p)
        heads.append(h)
        lanes += [index] * len(s)
        n += len(s)
        if n >= n_max:
            break
    if not pts:
        return np.zeros((0, 2)), np.zeros(0), []
    return np.concatenate(pts), np.concatenate(heads), lanes


def meeting(ego_path: tuple, other_path: tuple) -> tuple[float, float, bool] | None:
    """``(ego's distance, other's distance, ahead)`` [m] to the first point of the ego's path
    that the other's comes within ``MEET`` of; ``ahead``: the other is there already, heading
    as the ego's path does. None where they never meet, or where the other follows the ego in
    its stream (it meets the ego's path at the ego, heading alike)."""
    (pe, he), (po, ho) = ego_path[:2], other_path[:2]
    if not len(pe) or not len(po):
        return None
    # paths whose bounding boxes lie farther apart than the widest meeting distance never meet
    if (np.any(pe.min(axis=0) - po.max(axis=0) > MEET_ACROSS)
            or np.any(po.min(axis=0) - pe.max(axis=0) > MEET_ACROSS)):
        return None
    diff = pe[:, None, :] - po[None, :, :]
    d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    turn = np.abs((he[:, None] - ho[None, :] + math.pi) % (2 * math.pi) - math.pi)
    alike = turn < PARALLEL
    along = alike | (turn > math.pi - PARALLEL)
    near = d < np.where(along, MEET, MEET_ACROSS)
    near[: int(BODY / PATH_STEP)] &= ~alike[: int(BODY / PATH_STEP)]  # followers: not met
    hits = np.argwhere(near)
    if not len(hits):
        return None
    # the meeting point: the closest pair of the first run of near points along the ego's path
    i0 = hits[0][0]
    run = hits[hits[:, 0] <= i0 + int(2 * MEET_ACROSS / PATH_STEP)]
    i, j = run[np.lexsort((run[:, 0], d[run[:, 0], run[:, 1]]))[0]]  # nearest, then earliest
    ego_d, their_d = i * PATH_STEP, j * PATH_STEP
    return round(float(ego_d), 3), round(float(their_d), 3), bool(alike[i, j] and their_d < BODY)


def _regulated(road: Any) -> bool:
    return callable(getattr(road, "enforce_road_rules", None))


def _gives_way(road: Any, ego_lane: Any, other: Any, other_lane: Any, distance: float,
               their_distance: float) -> bool:
    """Whether highway-env's rules stop ``other`` for the ego in time: only a regulated road
    (the intersection) stops anyone, only a controlled vehicle that is not an agent, where
    ``RegulatedRoad.respect_priorities`` makes it the one to yield on the lanes both will be
    on where their paths meet (lower priority; equal, the one farther from the point), and only
    where it can still stop short of the point braking at its comfortable deceleration."""
    if not _regulated(road) or not hasattr(other, "target_lane_index"):
        return False
    if type(other).__name__ == "MDPVehicle" or not hasattr(other, "route"):
        return False
    mine, theirs = getattr(ego_lane, "priority", 0), getattr(other_lane, "priority", 0)
    if theirs > mine or (theirs == mine and their_distance <= distance):
        return False
    brake = abs(float(getattr(other, "COMFORT_ACC_MIN", -3.0))) or 3.0
    return their_distance - BODY > float(other.speed) ** 2 / (2 * brake)


def crossings(road: Any, ego: Any, ids: dict[int, str], skip: set[int]) -> tuple[Crossing, ...]:
    """Every vehicle outside ``skip`` (the lanes' neighbours) whose path meets the ego's within
    ``PATH_RANGE``, nearest meeting point first."""
    network = road.network
    mine = path(network, ego)
    own_road = tuple(ego.lane_index[:2])  # its lanes show that road's cars
    out = []
    for v in road.vehicles:
        if v is ego or id(v) in skip or not hasattr(v, "lane_index"):
            continue
        if tuple(v.lane_index[:2]) == own_road:
            continue
        if np.linalg.norm(np.asarray(v.position) - np.asarray(ego.position)) > 2 * PATH_RANGE:
            continue
        theirs = path(network, v)
        met = meeting(mine, theirs)
        if met is None:
            continue
        i, j = int(round(met[0] / PATH_STEP)), int(round(met[1] / PATH_STEP))
        yields = _gives_way(road, network.get_lane(mine[2][i]), v,
                            network.get_lane(theirs[2][j]), met[0], met[1])
        out.append(Crossing(id=ids.get(id(v), "veh-1"), distance=met[0], their_distance=met[1],
                            speed=round(float(v.speed), 3), gives_way=yields, ahead=met[2]))
    return tuple(sorted(out, key=lambda c: (c.distance, c.their_distance, c.id)))


def _ring(network: Any) -> set[tuple[str, str]]:
    """The roads of a roundabout's ring: circular roads that lead back to themselves through
    circular roads only."""
    circ = {(a, b) for a, nexts in network.graph.items() for b, lanes in nexts.items()
            if lanes and type(lanes[0]).__name__ == "CircularLane"}
    ring = set()
    for a, b in circ:
        seen, todo = set(), [b]
        while todo:
            n = todo.pop()
            if n == a:
                ring.add((a, b))
                break
            if n in seen:
                continue
            seen.add(n)
            todo += [c for c in network.graph.get(n, {}) if (n, c) in circ]
    return ring


def _crossroads(network: Any) -> set[str]:
    """Nodes where a road branches three ways or more: an intersection (an exit's fork is two)."""
    return {n for n, nexts in network.graph.items() if len(nexts) >= 3}


def route(road: Any, ego: Any) -> Route | None:
    """The ego's way through the next junction on its route, a roundabout's ring or an
    intersection, where it reaches it within ``PATH_RANGE``; None elsewhere."""
    network = road.network
    segs = _segments(network, ego, 4 * PATH_RANGE)
    ring, cross = _ring(network), _crossroads(network)
    starts, at = [], 0.0  # metres from the ego to each segment's start
    for _index, s_from, s_to in segs:
        starts.append(at)
        at += s_to - s_from
    inside: list[int] = []
    for n, (index, _a, _b) in enumerate(segs):
        if (tuple(index[:2]) in ring) if ring else (index[0] in cross):
            inside.append(n)
        elif inside:
            break
    if not inside or starts[inside[0]] > PATH_RANGE:
        return None
    first, last = inside[0], inside[-1]
    kind = "roundabout" if ring else "intersection"
    approach = network.get_lane(segs[first - 1][0] if first > 0 else segs[0][0])
    # the turn: from the road before the junction to the one after it, each read on its
    # straight part where it has one (a roundabout's entries and exits curve into the ring)
    h0 = _straight_heading(network, segs[:first][::-1], at_end=True)
    if h0 is None:
        h0 = approach.heading_at(approach.length if first > 0 else segs[0][1])
    h1 = _straight_heading(network, segs[last + 1:], at_end=False)
    if h1 is None:
        end = network.get_lane(segs[last][0])
        h1 = end.heading_at(end.length)
    exit_number = (sum(len(network.graph.get(segs[n][0][1], {})) > 1 for n in inside)
                   if kind == "roundabout" else None)
    give_way = kind == "roundabout" or _outranked(network, cross, approach)
    return Route(junction=kind, turn=_turn(h0, h1),
                 enter_in=None if first == 0 else round(starts[first], 3),
                 leave_in=round(starts[last] + segs[last][2] - segs[last][1], 3),
                 exit_number=exit_number, give_way=bool(give_way))


def _straight_heading(network: Any, segs: list, at_end: bool) -> float | None:
    for index, _a, _b in segs:
        lane = network.get_lane(index)
        if type(lane).__name__ == "StraightLane":
            return float(lane.heading_at(lane.length if at_end else 0.0))
    return None


def _outranked(network: Any, cross: set[str], approach: Any) -> bool:
    """At an intersection, whether a road into it has higher priority than the ego's."""
    mine = getattr(approach, "priority", 0)
    return any(b in cross and lanes and getattr(lanes[0], "priority", 0) > mine
               for nexts in network.graph.values() for b, lanes in nexts.items())


def _turn(h0: float, h1: float) -> str:
    """The direction change from heading ``h0`` to ``h1``, in highway-env's frame (y points
    down on screen, so a positive heading change turns right)."""
    d = (h1 - h0 + math.pi) % (2 * math.pi) - math.pi
    if abs(d) < math.radians(30):
        return "straight"
    if abs(d) > math.radians(150):
        return "u-turn"
    return "right" if d > 0 else "left"


def success(uenv: Any) -> bool | None:
    """The scenario's own success at the end of an episode, None where it has none beyond not
    crashing (the straight highway, two-way traffic): the merge passed (the ego on the road
    after the ramp's end), the roundabout left by an exit, the intersection crossed (highway-
    env's own ``has_arrived``), the exit taken (its own ``_is_success``). A crash is no success.
    None also on a simulator without highway-env's road graph (EnvPool's ports).
    """
    road = getattr(uenv, "road", None)
    if road is None:
        return None
    ego = uenv.vehicle
    network = road.network
    arrived = getattr(uenv, "has_arrived", None)
    if callable(arrived):
        return bool(arrived(ego)) and not ego.crashed
    reached = getattr(uenv, "_is_success", None)
    if callable(reached) and type(uenv).__name__.startswith("Exit"):
        return bool(reached()) and not ego.crashed
    ring = _ring(network)
    if ring:  # on a road out of the ring, or the road after it
        nodes = {a for a, _b in ring}
        exits = {(a, b) for a, nexts in network.graph.items() for b in nexts
                 if a in nodes and (a, b) not in ring}
        beyond = {(b, c) for _a, b in exits for c in network.graph.get(b, {})}
        here = tuple(ego.lane_index[:2])
        return (here in exits or here in beyond) and not ego.crashed
    if type(uenv).__name__.startswith("Merge"):
        return ego.lane_index[0] == "c" and not ego.crashed
    return None



GOAL_RANGE = 600.0  # [m] how far ahead along the ego's road an exit or a merge's end is found
# [m] into a roundabout's exit road before the ego is on it: at its start the ring's outer lane
# is still the nearest (highway-env's ``lane_index``, which ``success`` reads)
ON_EXIT = 5.0


@dataclass(frozen=True)
class Goal:
    """What the scenario asks of the ego beyond not crashing (``success``), and what is left of
    the way there: where the goal is reached, the lane changes still to make and by when, and
    the time left. The straight highway and two-way traffic have none."""

    kind: str  # "exit" | "merge" | "roundabout" | "intersection"
    distance: float  # [m] along the ego's way to where the goal is reached; 0: reached
    lanes: int = 0  # lane changes still to make towards ``side``
    # "right" | "left": where the goal's lanes lie (an exit's, those that go on past a ramp's
    # end); a lane change the other way moves away from them
    side: str | None = None
    lanes_within: float | None = None  # [m] the lane changes must be made before here
    opens_in: float | None = None  # [m] the last of them can be made from here on (where an
    # exit lane begins); None: now
    time_left: float | None = None  # [s] left in the episode, where the scenario has a limit
    period: float = 1.0  # [s] between two decisions (the env's policy period)

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}


def _turns_off(network: Any, lane: Any, after: dict) -> bool:
    """Whether another road starts where ``lane`` stops (an exit), not nothing (a lane end)."""
    end = np.asarray(lane.position(lane.length, 0.0))
    return any(np.linalg.norm(np.asarray(o.position(0.0, 0.0)) - end) < 1.0
               for lanes in after.values() for o in lanes)


def _stops(network: Any, road: tuple, k: int) -> bool:
    """Whether lane ``k`` of ``road`` has no lane of its index on any road after it, where
    roads do go on (the whole road's end is no lane's)."""
    after = network.graph.get(road[1], {})
    return bool(after) and not any(len(lanes) > k for lanes in after.values())


def exit_lane(network: Any, lane_index: tuple, s_ego: float
              ) -> tuple[int, float | None, float] | None:
    """The first lane along the ego's road that turns off it (another road starts where it
    stops: exit-v0's exit lane), as ``(its index, metres to where it begins or None where it
    runs beside the ego already, metres to where it turns off)``, within ``GOAL_RANGE``; None
    where there is none. The road is followed while it goes on as one road (its lanes, less
    the lane that turned off)."""
    road = tuple(lane_index[:2])
    at = -float(s_ego)  # metres from the ego to the start of ``road``
    while at <= GOAL_RANGE:
        lanes = network.graph[road[0]][road[1]]
        after = network.graph.get(road[1], {})
        for k, lane in enumerate(lanes):
            if _stops(network, road, k) and _turns_off(network, lane, after):
                opens = None if at <= 0 else round(at, 3)
                return k, opens, round(at + float(lane.length), 3)
        onward = [n for n, ls in after.items() if len(ls) > 1]
        if len(onward) != 1:
            return None
        at += float(lanes[0].length)
        road = (road[1], onward[0])
    return None


def merge_end(network: Any, ego: Any) -> tuple[float, tuple, int] | None:
    """Where a lane of the ego's road ends ahead (a merge ramp's end; the road goes on with
    fewer lanes), as ``(metres along the ego's path to it, the road, the lane)``, within
    ``GOAL_RANGE``; None where no lane ends."""
    at = 0.0
    for index, s_from, s_to in _segments(network, ego, GOAL_RANGE):
        road = tuple(index[:2])
        at += s_to - s_from
        after = network.graph.get(road[1], {})
        for k, lane in enumerate(network.graph[road[0]][road[1]]):
            if _stops(network, road, k) and not _turns_off(network, lane, after):
                return round(at, 3), road, k
    return None


def _along(network: Any, ego: Any, done: Any) -> float | None:
    """Metres along the ego's path (its lane, then its route) to the start of the first
    segment for which ``done(road)`` holds, within ``GOAL_RANGE``; None where none does."""
    at = 0.0
    for index, s_from, s_to in _segments(network, ego, GOAL_RANGE):
        if done(tuple(index[:2])):
            return round(at, 3)
        at += s_to - s_from
    return None


def _exit_distance(uenv: Any) -> float:
    """How far into the road out of the intersection ``has_arrived`` counts arrival."""
    import inspect

    try:
        return float(inspect.signature(uenv.has_arrived).parameters["exit_distance"].default)
    except (KeyError, TypeError, ValueError):
        return 25.0


def goal(uenv: Any) -> Goal | None:
    """The ego's goal where the scenario's ``success`` is more than not crashing, read from
    highway-env's road, the ego's route and the env's clock: the intersection crossed (on the
    road out of it, ``has_arrived``'s ``exit_distance`` metres in), the roundabout left (on a
    road out of the ring, by the ego's route), the exit taken (into the lane that turns off
    the road: exit-v0's ``_is_success``), the merge passed (beyond the ramp's end, out of the
    lane that ends). None on the straight highway, two-way traffic, u-turn-v0, EnvPool's ports
    and where the goal is out of reach (the exit passed)."""
    road = getattr(uenv, "road", None)
    if road is None:
        return None
    ego, network = uenv.vehicle, road.network
    config = getattr(uenv, "config", None) or {}
    period = 1.0 / float(config.get("policy_frequency") or 1)
    duration = config.get("duration")
    clock = (None if duration is None
             else round(max(float(duration) - float(getattr(uenv, "time", 0.0)), 0.0), 3))
    done = bool(success(uenv))
    here = tuple(followed_lane(ego))
    if callable(getattr(uenv, "has_arrived", None)):
        if done:
            return Goal("intersection", 0.0, time_left=clock, period=period)
        into = _exit_distance(uenv)
        if "il" in here[0] and "o" in here[1]:  # on the road out, not yet far enough
            s = float(network.get_lane(here).local_coordinates(ego.position)[0])
            return Goal("intersection", round(max(into - s, 0.0), 3), time_left=clock,
                        period=period)
        d = _along(network, ego, lambda r: "il" in r[0] and "o" in r[1])
        return None if d is None else Goal("intersection", round(d + into, 3),
                                           time_left=clock, period=period)
    ring = _ring(network)
    if ring:
        if done:
            return Goal("roundabout", 0.0, time_left=clock, period=period)
        nodes = {a for a, _b in ring}
        out = {(a, b) for a, nexts in network.graph.items() for b in nexts
               if a in nodes and (a, b) not in ring}
        d = _along(network, ego, lambda r: r in out)
        return None if d is None else Goal("roundabout", round(d + ON_EXIT, 3),
                                           time_left=clock, period=period)
    name = type(uenv).__name__
    if name.startswith("Exit"):
        if done:
            return Goal("exit", 0.0, side="right", time_left=clock, period=period)
        lane_index = tuple(ego.lane_index)
        s = float(network.get_lane(lane_index).local_coordinates(ego.position)[0])
        found = exit_lane(network, lane_index, s)
        if found is None:
            return None
        k, opens, within = found
        target = tuple(getattr(ego, "target_lane_index", None) or lane_index)
        lane = target[2] if target[:2] == lane_index[:2] else lane_index[2]
        return Goal("exit", 0.0 if opens is None else max(opens, 0.0),
                    lanes=max(k - int(lane), 0), side="right", lanes_within=within,
                    opens_in=opens, time_left=clock, period=period)
    if name.startswith("Merge"):
        end = merge_end(network, ego)
        if end is None:  # past it
            return Goal("merge", 0.0, side="left", period=period)
        at, ending_road, k = end
        in_it = here[:2] == ending_road and here[2] == k
        return Goal("merge", at, lanes=int(in_it), side="left",
                    lanes_within=at if in_it else None, period=period)
    return None


def joining(road: Any, ego: Any, skip: set[int], length: float = 200.0
            ) -> list[tuple[Any, int]]:
    """Vehicles off the ego's road whose path leads into a lane of a road ahead on the ego's
    path that ends there (merge-v0's ramp, before its car reaches the ego's road): each with
    the lane of the ego's road it will merge into, the lane beside the ending one on the side
    where the road goes on; within ``length`` of the ego, whose path is followed twice as far.
    ``skip``: the lanes' neighbours. Only a road with a lane that ends has any."""
    network = road.network
    ends = {}  # (road, ending lane) -> the lane it merges into
    own = tuple(ego.lane_index[:2])
    for index, _a, _b in _segments(network, ego, 2 * length):  # the roads it drives onto
        r = tuple(index[:2])
        lanes = network.graph[r[0]][r[1]]
        after = network.graph.get(r[1], {})
        for k, lane in enumerate(lanes):
            if _stops(network, r, k) and not _turns_off(network, lane, after):
                into = k - 1 if k > 0 and not _stops(network, r, k - 1) else k + 1
                if 0 <= into < len(network.graph[own[0]][own[1]]):
                    ends[(r, k)] = into
    if not ends:
        return []
    out = []
    for v in road.vehicles:
        if v is ego or id(v) in skip or not hasattr(v, "lane_index"):
            continue
        if tuple(v.lane_index[:2]) == own:
            continue  # on the ego's road: its lanes show it
        if np.linalg.norm(np.asarray(v.position) - np.asarray(ego.position)) > length:
            continue
        for index, _a, _b in _segments(network, v, length):
            key = (tuple(index[:2]), int(index[2]))
            if key in ends:
                out.append((v, ends[key]))
                break
    return out
