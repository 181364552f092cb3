"""What happens next: each available action followed by a few seconds of plain continuation.

The look-ahead backend ranks actions by these projections. Pure and deterministic: the ego
follows highway-env's own controllers (first-order speed response towards the meta-action's
target speed, a lane change that leaves the old lane after about a second), neighbours keep
their speed, and a neighbour that is changing lane (``Scene.extra["merging"]``) counts in both
lanes. No env copy is stepped, so a projection costs well under a millisecond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from offline_llmrl.scene import VEHICLE_LENGTH, Neighbour, Scene, lane_end

KP_A = 1 / 0.6  # [1/s], highway-env's ControlledVehicle speed gain
DEFAULT_TARGET_SPEEDS = (20.0, 25.0, 30.0)  # [m/s], MDPVehicle's
DT = 0.25  # [s] projection step
ENTER_TARGET_S = 0.4  # [s] a lane change occupies the target lane from here on
LEAVE_ORIGIN_S = 1.2  # [s] and the old lane until here
MERGE_ENTER_S = 0.5  # [s] a neighbour changing lane occupies its target lane from here on
# [m/s^2] how hard a car behind in the ego's own lane brakes for it at most (highway-env's IDM
# brakes down to -ACC_MAX, 6 m/s^2, its comfortable limit is 5)
REAR_BRAKE = 5.0


@dataclass(frozen=True)
class Horizon:
    """A style's look-ahead: how far, and which margins count as unsafe."""

    seconds: float = 3.0  # projection length
    ttc: float = 4.0  # [s] time to collision below this costs
    headway: float = 1.0  # [s] time headway (gap / own speed) below this costs
    rear: float = 1.0  # [s] time gap of a car behind in a lane the ego enters


STYLE_HORIZONS: dict[str, Horizon] = {
    "default": Horizon(),
    "refined": Horizon(),
    "conservative": Horizon(seconds=4.0, ttc=6.0, headway=1.5, rear=1.5),
    "aggressive": Horizon(seconds=2.5, ttc=2.5, headway=0.6, rear=0.6),
}

# cost weights: a crash outweighs every margin; margins outweigh speed
CRASH = 100.0
TTC = 2.0
HEADWAY = 1.0
REAR = 1.0
SPEED = 0.5
LANE_CHANGE = 0.05  # a lane change that gains nothing loses to keeping the lane
TIGHT = 0.5  # a margin short by less than this share is tight, more is very tight
LEVELS = ("clear", "tight", "very tight", "crash")


@dataclass(frozen=True)
class Projection:
    """One action's projected outcome; ``cost`` ranks (lower is better)."""

    action: str
    crash_s: float | None  # time of the first projected contact, None if none
    min_ttc: float | None  # [s] smallest time to collision with the car ahead (None: never closing)
    min_headway: float | None  # [s] smallest time headway (None: nobody ahead)
    min_rear_gap: float | None  # [s] smallest time gap of a car behind in an entered lane
    mean_speed: float  # [m/s]
    margin: float  # worst shortfall below a margin over the projection, 0 (none) to 1
    cost: float  # the weighted sum (crash, margins integrated over time, speed lost)
    lane_change: bool = False

    @property
    def level(self) -> int:
        """0 clear, 1 tight (a margin short by under half), 2 very tight, 3 crash."""
        if self.crash_s is not None:
            return 3
        return 0 if self.margin <= 0 else (1 if self.margin < TIGHT else 2)

    @property
    def crashes(self) -> bool:
        return self.crash_s is not None


def target_speeds(scene: Scene) -> tuple[float, ...]:
    speeds = scene.extra.get("target_speeds")
    return tuple(float(s) for s in speeds) if speeds else DEFAULT_TARGET_SPEEDS


def _speed_index(speed: float, speeds: tuple[float, ...]) -> int:
    """MDPVehicle.speed_to_index: the closest allowed speed on a uniform grid."""
    if len(speeds) < 2:
        return 0
    x = (speed - speeds[0]) / (speeds[-1] - speeds[0])
    return int(min(max(round(x * (len(speeds) - 1)), 0), len(speeds) - 1))


def target_speed(scene: Scene, action: str) -> float:
    """The speed the ego tracks after ``action`` (FASTER/SLOWER step from the current speed)."""
    speeds = target_speeds(scene)
    here = _speed_index(scene.ego.speed, speeds)
    if action == "FASTER":
        return speeds[min(here + 1, len(speeds) - 1)]
    if action == "SLOWER":
        return speeds[max(here - 1, 0)]
    current = scene.extra.get("target_speed")
    return float(current) if current is not None else speeds[here]


def target_lane(scene: Scene, action: str) -> int:
    if action == "LANE_LEFT" and scene.lane(scene.ego.lane - 1) is not None:
        return scene.ego.lane - 1
    if action == "LANE_RIGHT" and scene.lane(scene.ego.lane + 1) is not None:
        return scene.ego.lane + 1
    return scene.ego.lane


def _obstacles(scene: Scene) -> dict[int, list[tuple[float, float, float]]]:
    """Per lane: ``(x0, velocity, enters_at)`` of each neighbour, x0 relative to the ego (+
    ahead), its velocity along the ego's direction (negative: oncoming)."""
    merging: dict[str, int] = scene.extra.get("merging", {})
    out: dict[int, list[tuple[float, float, float]]] = {lv.index: [] for lv in scene.lanes}

    def add(nb: Neighbour | None, sign: float, lane: int) -> None:
        if nb is None:
            return
        out[lane].append((sign * nb.distance, nb.velocity, 0.0))
        to = merging.get(nb.id)
        if to is not None and to in out and to != lane:
            out[to].append((sign * nb.distance, nb.velocity, MERGE_ENTER_S))

    for lv in scene.lanes:
        add(lv.ahead, 1.0, lv.index)
        add(lane_end(lv), 1.0, lv.index)  # its end, a standing car there
        add(lv.behind, -1.0, lv.index)
    for c in scene.crossings:  # a car ahead on the route, beyond the ego's road
        if c.ahead and not c.gives_way and scene.ego.lane in out:
            out[scene.ego.lane].append((c.distance, c.speed, 0.0))
    return out


def _crossing_margins(scene: Scene, x: float, v: float, t: float, horizon: Horizon
                      ) -> tuple[bool, float, float]:
    """At time ``t``, the ego ``x`` metres along its path at speed ``v``: whether it touches a
    crossing car (both within a length of the point where their paths meet; the crossing
    keeps its speed, one that gives way is left out), and the worst shortfalls below the
    time-to-collision margin (the ego closing on a point the other occupies) and the rear
    margin (the other closing on a point the ego occupies), 0 to 1."""
    touch, worst_ttc, worst_rear = False, 0.0, 0.0
    for c in scene.crossings:
        if c.gives_way or c.ahead:
            continue
        ego_to = c.distance - x  # + : the point is still ahead of the ego
        them_to = c.their_distance - c.speed * t
        if abs(ego_to) < VEHICLE_LENGTH and abs(them_to) < VEHICLE_LENGTH:
            touch = True
        elif abs(them_to) < VEHICLE_LENGTH and ego_to > 0 and v > 0.1:
            ttc = (ego_to - VEHICLE_LENGTH) / v
            worst_ttc = max(worst_ttc, 1 - max(ttc, 0.0) / horizon.ttc)
        elif abs(ego_to) < VEHICLE_LENGTH and them_to > 0 and c.speed > 0.1:
            gap = (them_to - VEHICLE_LENGTH) / c.speed
            worst_rear = max(worst_rear, 1 - max(gap, 0.0) / horizon.rear)
    return touch, worst_ttc, worst_rear


JUNCTION_SECONDS = 5.0  # [s]


def horizon_for(scene: Scene, horizon: Horizon) -> Horizon:
    """The style's horizon, looking at least ``JUNCTION_SECONDS`` ahead where crossing traffic
    meets the ego's path: at a junction's speeds a few seconds reach only the first metres."""
    crossing = any(not c.ahead for c in scene.crossings)  # a car ahead on the route: no
    if crossing and horizon.seconds < JUNCTION_SECONDS:
        return replace(horizon, seconds=JUNCTION_SECONDS)
    return horizon


def project(scene: Scene, action: str, horizon: Horizon = Horizon()) -> Projection:
    """Follow ``action`` for ``horizon.seconds`` (``horizon_for`` the scene) and score what
    happens."""
    horizon = horizon_for(scene, horizon)
    lane0, lane1 = scene.ego.lane, target_lane(scene, action)
    v_target = target_speed(scene, action)
    obstacles = _obstacles(scene)
    # cars behind in the own lane: [position, speed], braking for the ego (IDM) rather than
    # driving through it at their speed; one that cannot brake in time runs into it
    # (one already level with the ego, less than a length behind, is left as it was)
    def braking(o: tuple[float, float, float]) -> bool:
        return o[0] <= -VEHICLE_LENGTH and not o[2]

    rear_own = [[x0, vo] for x0, vo, enters in obstacles.get(lane0, ())
                if braking((x0, vo, enters))]
    obstacles = {k: [o for o in obs if k != lane0 or not braking(o)]
                 for k, obs in obstacles.items()}
    v, x, t = scene.ego.speed, 0.0, 0.0
    crash_s = min_ttc = min_hw = min_rear = None
    margin_cost = speed_sum = worst = 0.0
    n = 0
    while t < horizon.seconds - 1e-9:
        v += KP_A * (v_target - v) * DT
        v = max(v, 0.0)
        x += v * DT
        t += DT
        n += 1
        speed_sum += v
        in_origin = lane1 == lane0 or t < LEAVE_ORIGIN_S
        for car in rear_own:
            car[1] = max(car[1] - REAR_BRAKE * DT, min(car[1], v))
            car[0] += car[1] * DT
            if in_origin and car[0] > x - VEHICLE_LENGTH and crash_s is None:
                crash_s = t  # it could not stop behind the ego
        lanes = {lane1} if lane1 == lane0 else set()
        if lane1 != lane0:
            if t >= ENTER_TARGET_S:
                lanes.add(lane1)
            if t < LEAVE_ORIGIN_S:
                lanes.add(lane0)
        worst_ttc = worst_hw = worst_rear = 0.0
        for lane in lanes:
            for x0, vo, enters in obstacles.get(lane, ()):
                if t < enters:
                    continue
                gap = x0 + vo * t - x  # + : the other car is ahead
                # ahead a step before and now level or behind: the ego ran into it, however
                # far it moved in one step (two-way traffic closes at 50 m/s and more, a
                # standing car or a lane's end at the ego's whole speed)
                before = x0 + vo * (t - DT) - (x - v * DT)
                crossed = before > 0 >= gap
                if gap <= 0 and lane == lane0 and not crossed:
                    continue  # one changing into the own lane behind the ego: it brakes too
                if (abs(gap) < VEHICLE_LENGTH or crossed) and crash_s is None:
                    crash_s = t
                free = abs(gap) - VEHICLE_LENGTH
                if gap > 0:  # ahead
                    if v > 0.1:
                        hw = max(free, 0.0) / v
                        min_hw = hw if min_hw is None else min(min_hw, hw)
                        worst_hw = max(worst_hw, 1 - hw / horizon.headway)
                    closing = v - vo
                    if closing > 0:
                        ttc = max(free, 0.0) / closing
                        min_ttc = ttc if min_ttc is None else min(min_ttc, ttc)
                        worst_ttc = max(worst_ttc, 1 - ttc / horizon.ttc)
                elif vo > 0.1:  # a car behind in the lane the ego moves into
                    rear = max(free, 0.0) / vo
                    min_rear = rear if min_rear is None else min(min_rear, rear)
                    worst_rear = max(worst_rear, 1 - rear / horizon.rear)
        if scene.crossings:
            touch, c_ttc, c_rear = _crossing_margins(scene, x, v, t, horizon)
            if touch and crash_s is None:
                crash_s = t
            worst_ttc, worst_rear = max(worst_ttc, c_ttc), max(worst_rear, c_rear)
        margin_cost += (TTC * worst_ttc + HEADWAY * worst_hw + REAR * worst_rear) * DT
        worst = max(worst, worst_ttc, worst_hw, worst_rear)
    speeds = target_speeds(scene)
    span = max(speeds[-1] - speeds[0], 1e-9)
    mean_v = speed_sum / max(n, 1)
    cost = margin_cost / horizon.seconds + SPEED * max(0.0, (speeds[-1] - mean_v) / span)
    if crash_s is not None:
        cost += CRASH * (1.0 + (horizon.seconds - crash_s) / horizon.seconds)
    if lane1 != lane0:
        cost += LANE_CHANGE
    return Projection(action, crash_s, min_ttc, min_hw, min_rear, mean_v, round(worst, 6),
                      cost, lane1 != lane0)


PREFERENCE = ("FASTER", "IDLE", "LANE_LEFT", "LANE_RIGHT", "SLOWER")  # ties, in this order

# The route (``Scene.goal``): the spare an action must leave to keep the goal comfortably
# within reach, in seconds of the time limit and in decisions for the lane changes still to
# make before the exit lane turns off; an action that leaves less is late, the later the
# worse, and one more than ``ROUTE_HOPELESS_S`` behind gives the goal up (every action that
# does ranks as without a goal: nothing is gained by risk)
ROUTE_SLACK_S = 1.5
ROUTE_SLACK_DECISIONS = 2
ROUTE_HOPELESS_S = 2.0
ROUTE_STEP_S = 0.25  # [s] spare differing by less than this ties
# the worst level at which the route may rank an action above a better-marked one that gives
# the route up: 2, very tight; a projected crash never outranks an action clear of one
ROUTE_LEVEL = 2
KEEPS, LATE, GIVES_UP = 0, 1, 2  # an action's route cost


def _room(scene: Scene, lane: int) -> float:
    lv = scene.lane(lane)
    return lv.ahead.distance if lv is not None and lv.ahead is not None else 1e6


def _one_period(scene: Scene, action: str, period: float) -> tuple[float, float]:
    """``(metres moved, speed)`` after one decision period of ``action`` (the projection's own
    first-order speed response)."""
    v, x, t, v_target = scene.ego.speed, 0.0, 0.0, target_speed(scene, action)
    while t < period - 1e-9:
        v = max(v + KP_A * (v_target - v) * DT, 0.0)
        x += v * DT
        t += DT
    return x, v


def toward(scene: Scene, action: str) -> int:
    """+1 for a lane change towards the goal's side, -1 away from it, 0 otherwise (no goal,
    no side, no lane change the road allows)."""
    g = scene.goal
    lane = target_lane(scene, action)
    if g is None or g.side is None or lane == scene.ego.lane:
        return 0
    right = lane > scene.ego.lane
    return 1 if right == (g.side == "right") else -1


def route_spare(scene: Scene, action: str) -> float:
    """[s] How much spare ``action`` leaves for the scene's goal after one decision, beyond
    the slack it should keep (``ROUTE_SLACK_S``, ``ROUTE_SLACK_DECISIONS``): >= 0 keeps the
    goal comfortably within reach. Time: the time left less the time the distance left takes
    at the ego's top target speed, and reaching that speed (the first-order lag); lane changes:
    the decisions left before their deadline at the speed the action leaves (the last one
    after its lane opens) less the lane changes still to make, in decision periods. A goal
    reached is kept (infinite spare) by all but a lane change away from its lane. Infinite
    where the scene has no goal."""
    g = scene.goal
    if g is None:
        return math.inf
    way = toward(scene, action)
    if g.distance <= 0 and g.lanes == 0 and g.lanes_within is None:
        return -math.inf if way < 0 else math.inf  # reached: leaving its lane gives it up
    moved, v1 = _one_period(scene, action, g.period)
    lanes = max(g.lanes - way, 0)
    spare = math.inf
    if g.time_left is not None:
        v_max = max(max(target_speeds(scene)), 0.1)
        rest = max(g.distance - moved, 0.0)
        need = (rest + max(v_max - v1, 0.0) / KP_A) / v_max + (g.period if lanes else 0.0)
        spare = g.time_left - g.period - need - ROUTE_SLACK_S
    if lanes and g.lanes_within is not None:
        step = max(v1, 0.1) * g.period  # metres a decision
        decisions = math.floor((g.lanes_within - moved) / step)
        if g.time_left is not None:
            decisions = min(decisions, math.floor((g.time_left - g.period) / g.period))
        last = math.floor((g.lanes_within - max(g.opens_in or 0.0, moved)) / step)
        if last < 1:
            return -math.inf
        spare = min(spare, (decisions - lanes - ROUTE_SLACK_DECISIONS) * g.period)
    return spare


def route_cost(scene: Scene, action: str) -> int:
    """``KEEPS`` (``route_spare`` >= 0, and for every action where the scene has no goal),
    ``LATE`` (less spare, not more than ``ROUTE_HOPELESS_S`` behind), ``GIVES_UP``."""
    return spare_cost(route_spare(scene, action))


def spare_cost(spare: float) -> int:
    """The route cost of ``spare`` seconds (``route_spare``)."""
    return KEEPS if spare >= 0 else LATE if spare >= -ROUTE_HOPELESS_S else GIVES_UP


def route_key(scene: Scene, action: str) -> tuple[int, float]:
    """``(route_cost, lateness)``, lower first: among late actions the one with most spare,
    to ``ROUTE_STEP_S``."""
    spare = route_spare(scene, action)
    cost = spare_cost(spare)
    return cost, (-round(spare / ROUTE_STEP_S) if cost == LATE else 0)


def rank_projections(scene: Scene, horizon: Horizon = Horizon(), route: bool = True
                     ) -> list[Projection]:
    """The available actions' projections, best first.

    Lexicographic, so that a text with each action's level (clear, tight, very tight, crash)
    and which lane has most room carries the whole decision: the lowest level first (among
    crashes, the latest), then the most speed kept, then keeping the lane, then the lane with
    more free road ahead, then ``PREFERENCE``.

    Where the scene has a goal (``Scene.goal``; ``route``: use it), a projected crash still
    ranks last, but among the others an action that keeps the goal within reach
    (``route_cost``) ranks above one that is late for it or gives it up, up to ``ROUTE_LEVEL``
    (very tight); then the level, then a lane change away from the goal's lanes last, then as
    above. Without a goal the ranking is the one above, whatever ``route`` says.
    """
    avail = [a for a in PREFERENCE if a in scene.available_actions]
    projections = [project(scene, a, horizon) for a in avail]

    def key(p: Projection) -> tuple:
        return (p.level, -(p.crash_s or 0.0), -round(p.mean_speed, 1), p.lane_change,
                -_room(scene, target_lane(scene, p.action)), PREFERENCE.index(p.action))

    if not route or scene.goal is None:
        return sorted(projections, key=key)
    costs = {p.action: route_key(scene, p.action) for p in projections}
    hopeless = all(c[0] == GIVES_UP for c in costs.values())

    def by_route(p: Projection) -> tuple:
        over = p.level > ROUTE_LEVEL
        cost = (0, 0) if hopeless else costs[p.action]
        return (over, p.level if over else 0, -(p.crash_s or 0.0), cost, p.level,
                toward(scene, p.action) < 0) + key(p)[2:]

    return sorted(projections, key=by_route)
