"""The structured snapshot of a highway scene, and the headway safety rules.

Everything here is pure: the same env state gives the same ``Scene`` and the same text.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from offline_llmrl.actions import ACTIONS, env_actions
from offline_llmrl.fastsim import CHANGING_LANE_VY, LANE_WIDTH, ON_LANE, V_RANGE, X_RANGE
from offline_llmrl.junction import (
    Crossing,
    Goal,
    Route,
    crossings,
    goal,
    has_junction,
    joining,
    route,
)

VEHICLE_LENGTH = 5.0  # [m], the reference code's L
VIEW_RANGE = 200.0  # [m], neighbours farther than this are not reported
# [m/s] a car is oncoming only when it moves against the ego faster than this: a stopped
# (crashed) car is no oncoming traffic, whatever rounding leaves of its speed
ONCOMING_MIN_SPEED = 0.5
MIN_HEADWAY_SPEED = 0.1  # [m/s]: below it a time headway says nothing (a stopped car)


@dataclass(frozen=True)
class Headways:
    """Time headways [s] of the safety rules; the paper's reference numbers by default."""

    accelerate: float = 5.0
    keep_speed: float = 5.0
    decelerate: float = 3.0
    lane_change: float = 3.0
    accel_delta: float = 4.0  # [m/s] speed gained by FASTER
    decel_delta: float = 3.0  # [m/s] speed lost by SLOWER


DEFAULT_HEADWAYS = Headways()

# Style profiles: the headways [s] a driving style applies; the prompt's style text names the
# same intent, the rules backend decides with them and the compact scene marks safety with them.
STYLE_HEADWAYS: dict[str, Headways] = {
    "default": DEFAULT_HEADWAYS,
    "refined": DEFAULT_HEADWAYS,
    "conservative": Headways(accelerate=7.0, keep_speed=6.0, decelerate=4.0, lane_change=4.5),
    "aggressive": Headways(accelerate=3.0, keep_speed=3.5, decelerate=2.0, lane_change=2.0),
}


@dataclass(frozen=True)
class Neighbour:
    """A vehicle in some lane, relative to the ego."""

    id: str
    distance: float  # [m] longitudinal gap, centre to centre along the lane, always >= 0
    speed: float  # [m/s], its magnitude
    oncoming: bool = False  # driving against the ego's direction (two-way traffic)

    @property
    def velocity(self) -> float:
        """[m/s] along the ego's direction of travel: negative for oncoming traffic, so that
        ``ego speed - velocity`` is the closing speed for every rule and projection."""
        return -self.speed if self.oncoming else self.speed

    def to_dict(self) -> dict[str, Any]:
        """``oncoming`` only where it is true: a one-way road's scenes read as before."""
        d = asdict(self)
        if not self.oncoming:
            del d["oncoming"]
        return d


@dataclass(frozen=True)
class LaneView:
    index: int
    ahead: Neighbour | None
    behind: Neighbour | None
    # [m] how far behind the ego this lane was observed; None: the whole view range. A scene
    # read from a Kinematics observation sees only vehicles less than 2 lengths behind, so
    # ``behind is None`` there means "nobody within that distance", not "nobody behind".
    behind_seen: float | None = field(default=None, compare=False)
    # [m] from the ego to where this lane ends (a merge ramp), where that is within the view
    # range; None: it goes on. The rules treat the end as a standing car.
    ends_in: float | None = None
    # [m] from the ego to where this lane turns off the road (an exit); not an obstacle
    exit_in: float | None = None


@dataclass(frozen=True)
class Ego:
    lane: int
    x: float
    speed: float


@dataclass(frozen=True)
class Safety:
    lane_left: bool | None  # None: no lane there
    lane_right: bool | None
    accelerate: bool
    keep_speed: bool
    decelerate: bool


@dataclass(frozen=True)
class Scene:
    ego: Ego
    lanes: tuple[LaneView, ...]
    safety: Safety
    available_actions: tuple[str, ...]
    crashed: bool = field(default=False, compare=False)  # not part of the JSON form
    extra: dict[str, Any] = field(default_factory=dict, compare=False)
    # at a junction (roundabout, intersection): the ego's way through it, and the vehicles
    # whose paths meet the ego's outside its lanes; a road without junctions has neither
    route: Route | None = None
    crossings: tuple[Crossing, ...] = ()
    # where the scenario asks the ego to go (an exit, a merge's end, out of a roundabout or an
    # intersection in time) and what is left of the way; None on the straight highway
    goal: Goal | None = None

    @property
    def current(self) -> LaneView:
        return self.lanes[self.ego.lane]

    def lane(self, index: int) -> LaneView | None:
        return self.lanes[index] if 0 <= index < len(self.lanes) else None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form printed by ``describe --json``."""
        return {
            "ego": asdict(self.ego),
            "lanes": [
                {
                    "index": lv.index,
                    "ahead": lv.ahead.to_dict() if lv.ahead else None,
                    "behind": lv.behind.to_dict() if lv.behind else None,
                    **({} if lv.behind_seen is None else {"behind_seen_m": lv.behind_seen}),
                    **({} if lv.ends_in is None else {"ends_in_m": lv.ends_in}),
                    **({} if lv.exit_in is None else {"exit_in_m": lv.exit_in}),
                }
                for lv in self.lanes
            ],
            **({} if self.route is None else {"route": self.route.to_dict()}),
            **({"crossings": [c.to_dict() for c in self.crossings]} if self.crossings else {}),
            **({} if self.goal is None else {"goal": self.goal.to_dict()}),
            "safety": asdict(self.safety),
            "available_actions": list(self.available_actions),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        def nb(d: dict | None) -> Neighbour | None:
            return Neighbour(**d) if d else None

        return cls(
            ego=Ego(**data["ego"]),
            lanes=tuple(
                LaneView(lv["index"], nb(lv["ahead"]), nb(lv["behind"]), lv.get("behind_seen_m"),
                         lv.get("ends_in_m"), lv.get("exit_in_m"))
                for lv in data["lanes"]
            ),
            safety=Safety(**data["safety"]),
            available_actions=tuple(data["available_actions"]),
            route=Route(**{"exit_number": None, **data["route"]}) if data.get("route") else None,
            crossings=tuple(Crossing(**c) for c in data.get("crossings", ())),
            goal=Goal(**data["goal"]) if data.get("goal") else None,
        )

    @classmethod
    def from_env(cls, env: Any, headways: Headways = DEFAULT_HEADWAYS) -> Scene:
        """Read the scene from a highway-env environment (wrapped or not), or from the
        observation of an env that has no road objects (EnvPool's, ``fastsim``)."""
        uenv = env.unwrapped
        observed = getattr(uenv, "kinematics", None)
        if callable(observed):
            return cls.from_observation(**observed(), headways=headways)
        road, ego = uenv.road, uenv.vehicle
        network = road.network
        ego_lane_index = ego.lane_index
        side = sorted(network.all_side_lanes(ego_lane_index), key=lambda li: li[2])
        # vehicles by their index on the road; standing objects (a merge ramp's end) by theirs
        ids = {id(v): f"veh{i}" for i, v in enumerate(road.vehicles)}
        ids.update({id(o): f"obstacle{i}" for i, o in enumerate(getattr(road, "objects", ()))})
        lanes = []
        merging: dict[str, int] = {}  # neighbours changing lane: id -> the lane they move to
        in_lanes: set[int] = set()  # the lanes' neighbours: no crossing traffic
        for lane_index in side:
            lane = network.get_lane(lane_index)
            s_ego = lane.local_coordinates(ego.position)[0]
            front, rear = road.neighbour_vehicles(ego, lane_index)
            in_lanes.update(id(v) for v in (front, rear) if v is not None)
            for v in (front, rear):
                to = getattr(v, "target_lane_index", None)
                if v is not None and to is not None and to[2] != v.lane_index[2]:
                    merging[ids.get(id(v), "veh-1")] = int(to[2])
            ends_in, exit_in = _lane_end(network, lane_index, s_ego)
            lanes.append(
                LaneView(
                    index=lane_index[2],
                    ahead=_neighbour(front, lane, s_ego, ids),
                    behind=_neighbour(rear, lane, s_ego, ids),
                    ends_in=ends_in,
                    exit_in=exit_in,
                )
            )
        junction = has_junction(network)
        if junction:  # traffic that will merge into the ego's lanes (a ramp's, a lane's end)
            lanes = _merge_into(lanes, road, ego, ego_lane_index, ids, in_lanes, merging)
        lanes_t = tuple(lanes)
        ego_v = Ego(lane=ego_lane_index[2], x=float(ego.position[0]), speed=float(ego.speed))
        names = env_actions(uenv)  # the env's own indices (intersection-v0: 0 is SLOWER)
        available = tuple(names[a] for a in sorted(uenv.get_available_actions()))
        crossing = crossings(road, ego, ids, in_lanes) if junction else ()
        return cls(
            ego=ego_v,
            lanes=lanes_t,
            safety=assess(ego_v, lanes_t, headways, crossing),
            available_actions=available,
            crashed=bool(ego.crashed),
            extra=_controls(ego, merging),
            route=route(road, ego) if junction else None,
            crossings=crossing,
            goal=goal(uenv) if junction else None,
        )


    @classmethod
    def from_observation(cls, obs: Any, lanes: int, speed: float, crashed: bool,
                         available: tuple[str, ...], target_speed: float | None = None,
                         target_speeds: tuple[float, ...] | None = None,
                         behind_seen: float | None = None,
                         headways: Headways = DEFAULT_HEADWAYS) -> Scene:
        """The scene of a straight highway of ``lanes`` lanes from highway-env's Kinematics
        observation (presence, x, y, vx, vy; the ego's row first and absolute, the others
        relative to it, normalized and clipped as highway-env does, sorted by distance).

        A vehicle is in lane k where its lateral offset from the lane centre is at most 3 m
        (``Road.neighbour_vehicles``' margin), ahead at a gap >= 0, behind below it: the same
        rule as ``from_env``, so wherever a vehicle is in the observation the two agree.
        ``behind_seen``: how far behind the observation looks (highway-env's Kinematics
        observation keeps vehicles less than 2 lengths behind); each lane records it.
        Neighbours are named by their row (``veh3``); a neighbour moving sideways faster
        than 0.3 m/s is changing lane, towards the next lane in that direction.
        """
        o = np.asarray(obs, dtype=float)
        width = LANE_WIDTH * lanes
        ego_y, ego_vx, ego_vy = o[0, 2] * width, o[0, 3] * V_RANGE, o[0, 4] * V_RANGE
        ego_lane = int(np.clip(round(ego_y / LANE_WIDTH), 0, lanes - 1))
        seen = []  # (row, gap signed, y, speed, lateral speed, driving against the ego)
        for r in range(1, len(o)):
            if o[r, 0] < 0.5:
                continue
            vx, vy = ego_vx + o[r, 3] * V_RANGE, ego_vy + o[r, 4] * V_RANGE
            seen.append((r, o[r, 1] * X_RANGE, ego_y + o[r, 2] * width, math.hypot(vx, vy), vy,
                         vx < -ONCOMING_MIN_SPEED))
        merging: dict[str, int] = {}
        views = []
        for k in range(lanes):
            here = [v for v in seen if abs(v[2] - LANE_WIDTH * k) <= ON_LANE]
            front = min((v for v in here if v[1] >= 0), key=lambda v: v[1], default=None)
            rear = max((v for v in here if v[1] < 0), key=lambda v: v[1], default=None)
            for v in (front, rear):
                if v is not None and abs(v[4]) > CHANGING_LANE_VY:
                    pos = v[2] / LANE_WIDTH
                    to = math.floor(pos) + 1 if v[4] > 0 else math.ceil(pos) - 1
                    if 0 <= to < lanes and to != round(pos):
                        merging[f"veh{v[0]}"] = to
            views.append(LaneView(k, _observed(front), _observed(rear), behind_seen))
        lanes_t = tuple(views)
        ego_v = Ego(lane=ego_lane, x=float(o[0, 1] * X_RANGE), speed=float(speed))
        extra: dict[str, Any] = {"merging": merging}
        if target_speed is not None:
            extra["target_speed"] = float(target_speed)
        if target_speeds is not None:
            extra["target_speeds"] = tuple(float(s) for s in target_speeds)
        return cls(ego=ego_v, lanes=lanes_t, safety=assess(ego_v, lanes_t, headways),
                   available_actions=tuple(a for a in ACTIONS if a in set(available)),
                   crashed=bool(crashed), extra=extra)


def _merge_into(lanes: list[LaneView], road: Any, ego: Any, ego_lane_index: tuple,
                ids: dict[int, str], in_lanes: set[int], merging: dict[str, int]
                ) -> list[LaneView]:
    """The lanes with the traffic that will merge into them: a car ahead in a lane that ends
    is changing into the lane beside it (``merging``), and a car on a road that joins the
    ego's road in a lane that ends (merge-v0's ramp, ``junction.joining``) counts in the lane
    it will merge into, at its distance along that lane, where it is nearer than that lane's
    own car; one level with the ego (less than a length off) is left out: it merges behind or
    ahead of the ego, not into it. A road without an ending lane has neither."""
    views = {lv.index: lv for lv in lanes}
    for lv in lanes:
        into = lv.index - 1 if lv.index - 1 in views else lv.index + 1
        if (lv.ends_in is not None and lv.ahead is not None and into in views
                and lv.ahead.distance >= VEHICLE_LENGTH):
            merging.setdefault(lv.ahead.id, into)
    for v, into in joining(road, ego, in_lanes):
        if into not in views:
            continue
        lane = road.network.get_lane((ego_lane_index[0], ego_lane_index[1], into))
        gap = float(lane.local_coordinates(v.position)[0] - lane.local_coordinates(
            ego.position)[0])
        if abs(gap) < VEHICLE_LENGTH or abs(gap) > VIEW_RANGE:
            continue
        nb = Neighbour(id=ids.get(id(v), "veh-1"), distance=round(abs(gap), 3),
                       speed=round(float(v.speed), 3))
        lv = views[into]
        where = "ahead" if gap > 0 else "behind"
        now = getattr(lv, where)
        if now is None or nb.distance < now.distance:
            views[into] = replace(lv, **{where: nb})
            in_lanes.add(id(v))
    return [views[lv.index] for lv in lanes]


def _observed(v: tuple | None) -> Neighbour | None:
    if v is None or abs(v[1]) > VIEW_RANGE:
        return None
    return Neighbour(id=f"veh{v[0]}", distance=round(abs(float(v[1])), 3),
                     speed=round(float(v[3]), 3), oncoming=bool(v[5]))


def _lane_end(network: Any, lane_index: tuple, s_ego: float) -> tuple[float | None, float | None]:
    """``(ends_in, exit_in)`` [m] from ``s_ego`` along lane ``lane_index``: where it ends (the
    road goes on with fewer lanes: a merge ramp), or where it turns off the road (a segment of
    another lane index starts where it stops: an exit), following the next segments while one
    still has a lane of that index. None, None where it goes on past the view range (every lane
    of a straight highway, a roundabout's ring) or where the whole road stops (the end of a
    finite env's road is no lane ending)."""
    _from, _to, k = lane_index
    lane = network.get_lane(lane_index)
    remaining = float(lane.length) - s_ego
    while remaining <= VIEW_RANGE:
        after = network.graph.get(_to, {})
        nexts = [n for n, lanes in after.items() if len(lanes) > k]
        if not nexts:
            if not after:
                return None, None
            end = np.asarray(lane.position(lane.length, 0.0))
            turns = any(np.linalg.norm(np.asarray(o.position(0.0, 0.0)) - end) < 1.0
                        for lanes in after.values() for o in lanes)
            at = round(float(max(remaining, 0.0)), 3)
            return (None, at) if turns else (at, None)
        _from, _to = _to, nexts[0]
        lane = network.get_lane((_from, _to, k))
        remaining += float(lane.length)
    return None, None


def lane_end(lv: LaneView) -> Neighbour | None:
    """The lane's end as a standing car there (highway-env puts an obstacle at a merge ramp's
    end); None where the lane goes on."""
    return None if lv.ends_in is None else Neighbour(id="lane end", distance=lv.ends_in,
                                                     speed=0.0)


def lead(lv: LaneView) -> Neighbour | None:
    """The lane's nearest obstacle ahead: its car ahead, or its end where that comes first."""
    end = lane_end(lv)
    if end is None or (lv.ahead is not None and lv.ahead.distance <= end.distance):
        return lv.ahead
    return end


def _controls(ego: Any, merging: dict[str, int]) -> dict[str, Any]:
    """What the look-ahead needs beyond the text: the ego's tracked and allowed speeds, and
    which neighbours are changing lane (not part of the JSON form or any prompt)."""
    out: dict[str, Any] = {"merging": merging}
    if getattr(ego, "target_speed", None) is not None:
        out["target_speed"] = float(ego.target_speed)
    speeds = getattr(ego, "target_speeds", None)
    if speeds is not None:
        out["target_speeds"] = tuple(float(s) for s in speeds)
    return out


def _neighbour(vehicle: Any, lane: Any, s_ego: float, ids: dict[int, str]) -> Neighbour | None:
    if vehicle is None:
        return None
    s_v = float(lane.local_coordinates(vehicle.position)[0])
    gap = abs(s_v - float(s_ego))  # a plain float: the scene is written as JSON
    if gap > VIEW_RANGE:
        return None
    # oncoming: heading against the lane the ego reads it in (two-way-v0's opposite lane lies
    # on the ego's left lane, and highway-env's neighbour_vehicles returns its cars there)
    against = (math.cos(float(vehicle.heading) - float(lane.heading_at(s_v))) < 0
               and float(vehicle.speed) > ONCOMING_MIN_SPEED)
    return Neighbour(id=ids.get(id(vehicle), "veh-1"), distance=round(gap, 3),
                     speed=round(float(vehicle.speed), 3), oncoming=bool(against))


def accelerate_safe(ego_speed: float, ahead: Neighbour | None, h: Headways = DEFAULT_HEADWAYS
                    ) -> bool:
    if ahead is None:
        return True
    return ahead.distance - 2 * VEHICLE_LENGTH > h.accelerate * (
        ego_speed + h.accel_delta - ahead.velocity)


def keep_speed_safe(ego_speed: float, ahead: Neighbour | None, h: Headways = DEFAULT_HEADWAYS
                    ) -> bool:
    if ahead is None:
        return True
    return ahead.distance - 2 * VEHICLE_LENGTH > h.keep_speed * (ego_speed - ahead.velocity)


def decelerate_safe(ego_speed: float, ahead: Neighbour | None, h: Headways = DEFAULT_HEADWAYS
                    ) -> bool:
    if ahead is None:
        return True
    return ahead.distance - VEHICLE_LENGTH > h.decelerate * (
        ego_speed - ahead.velocity - h.decel_delta)


def lane_change_safe(ego_speed: float, target: LaneView | None,
                     h: Headways = DEFAULT_HEADWAYS) -> bool | None:
    """Safe against both the vehicle ahead and the one behind in the target lane."""
    if target is None:
        return None
    ok = True
    if target.ahead is not None:
        ok &= target.ahead.distance - VEHICLE_LENGTH > h.lane_change * (
            ego_speed - target.ahead.velocity)
    if target.behind is not None:
        ok &= target.behind.distance - VEHICLE_LENGTH > h.lane_change * (
            target.behind.velocity - ego_speed)
    return bool(ok)


CROSSING_HORIZON = 6.0  # [s] a crossing farther off than this, for both, decides nothing yet


def arrival_times(speed: float, c: Crossing) -> tuple[float, float]:
    """``(ego, other)`` seconds to the point where ``c``'s path meets the ego's, the ego at
    ``speed``: infinite for one (almost) stopped, 0 for a crossing car standing at the point."""
    t_ego = c.distance / speed if speed > MIN_HEADWAY_SPEED else math.inf
    t_them = c.their_distance / c.speed if c.speed > MIN_HEADWAY_SPEED else (
        0.0 if c.their_distance < VEHICLE_LENGTH else math.inf)  # standing there, or not coming
    return t_ego, t_them


def crossing_clear(speed: float, c: Crossing, h: Headways = DEFAULT_HEADWAYS) -> bool:
    """Whether the ego, driving on at ``speed``, passes the point where ``c``'s path meets its
    own at least ``h.lane_change`` seconds apart from ``c`` (joining or crossing a stream is a
    lane change into it). A crossing that gives way, or that neither reaches within
    ``CROSSING_HORIZON``, is clear; the ego stopped before the point is clear."""
    if c.gives_way:
        return True
    if c.ahead:  # a car ahead on the route beyond the ego's road: the headway rule
        return keep_speed_safe(speed, Neighbour(c.id, c.distance, c.speed), h)
    t_ego, t_them = arrival_times(speed, c)
    if min(t_ego, t_them) > CROSSING_HORIZON:
        return True
    return abs(t_ego - t_them) >= h.lane_change


def assess(ego: Ego, lanes: tuple[LaneView, ...], h: Headways = DEFAULT_HEADWAYS,
           crossings: tuple[Crossing, ...] = ()) -> Safety:
    # a lane's end counts as a standing car ahead in it (``lead``)
    by_index = {lv.index: (lv if lv.ends_in is None else replace(lv, ahead=lead(lv)))
                for lv in lanes}
    ahead = by_index[ego.lane].ahead if ego.lane in by_index else None
    v = ego.speed

    def clear(speed: float) -> bool:
        return all(crossing_clear(speed, c, h) for c in crossings)

    # slowing down is safe where it clears every crossing, or stops the ego short of them
    stops_short = all(c.gives_way or decelerate_safe(
        v, Neighbour(c.id, c.distance, c.speed if c.ahead else 0.0), h) for c in crossings)
    return Safety(
        lane_left=lane_change_safe(v, by_index.get(ego.lane - 1), h),
        lane_right=lane_change_safe(v, by_index.get(ego.lane + 1), h),
        accelerate=accelerate_safe(v, ahead, h) and clear(v + h.accel_delta),
        keep_speed=keep_speed_safe(v, ahead, h) and clear(v),
        decelerate=decelerate_safe(v, ahead, h) and (clear(max(v - h.decel_delta, 0.0))
                                                      or stops_short),
    )


def room(scene: Scene, lane: int) -> float:
    """Free road ahead in a lane [m]; a lane with nobody ahead has all the view range."""
    lv = scene.lane(lane)
    if lv is None:
        return -1.0
    return lv.ahead.distance if lv.ahead else 1e6


def target_room(scene: Scene, lane_change: str) -> float:
    """``room`` of the lane that ``LANE_LEFT`` or ``LANE_RIGHT`` leads to."""
    return room(scene, scene.ego.lane + (-1 if lane_change == "LANE_LEFT" else 1))


def safety_with(scene: Scene, headways: Headways) -> Safety:
    """The scene's safety assessment under ``headways`` (the stored one for the default)."""
    if headways == DEFAULT_HEADWAYS:
        return scene.safety
    return assess(scene.ego, scene.lanes, headways, scene.crossings)


def safe_actions(scene: Scene, safety: Safety | None = None) -> dict[str, bool]:
    """Per-action safety among the available actions (FASTER, IDLE, SLOWER, lane changes)."""
    s = safety or scene.safety
    flags = {
        "LANE_LEFT": bool(s.lane_left),
        "IDLE": s.keep_speed,
        "LANE_RIGHT": bool(s.lane_right),
        "FASTER": s.accelerate,
        "SLOWER": s.decelerate,
    }
    return {a: flags[a] for a in scene.available_actions}


LANE_CHANGES = ("LANE_LEFT", "LANE_RIGHT")


def is_lane_change(action: str, scene: Scene) -> bool:
    """A lane change the road allows; at the road's edge LANE_LEFT/RIGHT does nothing.

    The one rule behind every ``lane_changes`` figure: training, evaluation and proxy runs.
    """
    return action in LANE_CHANGES and action in scene.available_actions


def time_headway(scene: Scene) -> float | None:
    """Seconds to the car ahead in the ego's lane at the ego's speed.

    None: nobody ahead, or the ego (almost) stopped.
    """
    lead = scene.current.ahead
    if lead is None or scene.ego.speed <= MIN_HEADWAY_SPEED:
        return None
    return lead.distance / scene.ego.speed


def _metres(d: float) -> str:
    return f"{d:.0f} m"


def _lanes_text(n: int, side: str | None) -> str:
    return f"{n} lane{'s' if n != 1 else ''} to the {side}"


def describe_goal(scene: Scene, gap: Any = _metres) -> str | None:
    """The scene's goal in one line, distances written by ``gap`` (the compact scene's bands,
    say), for a prompt to name beside the lanes: "take the exit: 3 lanes to the right, the exit
    lane begins in 120 m and turns off in 220 m; 9 s left". None where the scene has no goal
    (the straight highway)."""
    g = scene.goal
    if g is None:
        return None
    left = "" if g.time_left is None else f"; {g.time_left:.0f} s left"
    if g.kind == "exit":
        if g.distance <= 0 and g.lanes == 0 and g.lanes_within is None:
            return "exit taken: keep to the exit lane"
        if g.lanes == 0:
            return f"take the exit: you are in the exit lane, it turns off in " \
                   f"{gap(g.lanes_within)}{left}"
        where = ("the exit lane is beside you" if g.opens_in is None
                 else f"the exit lane begins in {gap(g.opens_in)}")
        return (f"take the exit: {_lanes_text(g.lanes, g.side)}, {where} and turns off in "
                f"{gap(g.lanes_within)}{left}")
    if g.kind == "merge":
        if g.distance <= 0:
            return "merge passed"
        text = f"pass the merge: the ramp's lane ends in {gap(g.distance)}"
        if g.lanes:
            text += f", your lane: move {_lanes_text(g.lanes, g.side)} before it ends"
        return text
    if g.distance <= 0:
        return f"{g.kind} {'left' if g.kind == 'roundabout' else 'crossed'}"
    what = "leave the roundabout by your exit" if g.kind == "roundabout" else (
        "cross the intersection")
    return f"{what}: {gap(g.distance)} to go{left}"
