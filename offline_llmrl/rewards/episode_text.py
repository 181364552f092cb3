"""rho3: the episode as a timeline a judge reads (the paper's parser f).

``Time 0:05 - Smooth Lane Change Right - Speed 65 mph - Safe Distance (headway 2.4 s)``
"""

from __future__ import annotations

import math

from offline_llmrl.rewards.episode import Episode, StepFact

MPS_TO_MPH = 2.236936
TAILGATING_S = 1.0  # time headway [s] under which the text says "Tailgating"
CLOSE_S = 2.0  # under which it says "Close Following"; the two-second rule
SPEED_DELTA = 1.0  # [m/s] speed change in one step that the text reports
HARD_BRAKE = 6.0  # [m/s] lost in one step: more than one notch of the 5 m/s speed targets


def clock(t: float) -> str:
    s = int(round(t))
    return f"{s // 60}:{s % 60:02d}"


def mph(v: float) -> int:
    return int(round(v * MPS_TO_MPH))


def _lane_name(lane: int, count: int) -> str:
    where = " (leftmost)" if lane == 0 else " (rightmost)" if lane == count - 1 else ""
    return f"lane {lane + 1} of {count}{where}"


def _event(f: StepFact) -> str:
    if f.crashed:
        return "Collision"
    side = f.lane_change
    if side is not None:
        return f"{'Smooth' if f.change_safe else 'Unsafe'} Lane Change {side}"
    dv = f.speed - f.speed_before
    if dv > SPEED_DELTA:
        return "Accelerate"
    if dv < -HARD_BRAKE:
        return "Brake Hard"
    if dv < -SPEED_DELTA:
        return "Slow Down"
    return "Keep Lane"


def _band(h: float | None) -> str:
    if h is None:
        return "Open Road"
    if h < TAILGATING_S:
        return "Tailgating"
    return "Close Following" if h < CLOSE_S else "Safe Distance"


def _headway_text(facts: list[StepFact]) -> str:
    band = _band(facts[0].headway_s)
    if band == "Open Road":
        return band
    h = min(f.headway_s for f in facts if f.headway_s is not None)
    return f"{band} ({'min headway' if len(facts) > 1 else 'headway'} {tenths(h)} s)"


def tenths(h: float) -> str:
    """Rounded down, so a headway just under a band's limit never reads as the limit."""
    return f"{math.floor(h * 10) / 10:.1f}"


def describe_episode(ep: Episode) -> str:
    """rho3: a timeline of what happened, one line per event, quiet stretches merged.

    ``Time 0:05 - Smooth Lane Change Right - Speed 65 mph - Safe Distance (headway 2.4 s)``
    """
    lines = [f"Episode: {ep.duration_s:.0f} s on a {ep.lanes_count}-lane highway; start in "
             f"{_lane_name(ep.start_lane, ep.lanes_count)} at {mph(ep.start_speed)} mph."]
    groups: list[list[StepFact]] = []
    for f in ep.facts:
        prev = groups[-1][-1] if groups else None
        # merge only quiet steps that read the same, so every event keeps its own line
        if (prev is not None and _event(f) == "Keep Lane" == _event(prev)
                and _band(f.headway_s) == _band(prev.headway_s) and mph(f.speed) == mph(prev.speed)):
            groups[-1].append(f)
        else:
            groups.append([f])
    for g in groups:
        first, last = g[0], g[-1]
        when = clock(first.time_s) if len(g) == 1 else f"{clock(first.time_s)}-{clock(last.time_s)}"
        parts = [f"Time {when}", _event(first), f"Speed {mph(last.speed)} mph"]
        if not first.crashed:
            parts.append(_headway_text(g))
        lines.append(" - ".join(parts))
    lines.append(_outcome(ep))
    return "\n".join(lines)


def _outcome(ep: Episode) -> str:
    t = ep.collision_time_s
    if t is not None:
        head = f"Outcome: collision at {clock(t)}"
    elif ep.truncated:
        head = f"Outcome: no collision; drove the full {ep.duration_s:.0f} s"
    else:
        head = f"Outcome: no collision; episode ended at {clock(ep.duration_s)}"
    n = ep.lane_changes
    h = ep.min_headway_s
    tail = [f"{n} lane change{'' if n == 1 else 's'}", f"mean speed {mph(ep.mean_speed)} mph",
            "no car ahead" if h is None else f"min headway {tenths(h)} s"]
    return head + "; " + "; ".join(tail) + "."


def describe_episode_compact(ep: Episode, headway_s: float = 1.0) -> str:
    """rho3 short enough for the bundled judge: the events a verdict turns on, then the sums.

    Only lane changes and a collision get a line; the summary gives what the timeline would
    make a reader add up (lane changes per minute, mean speed, the longest run of steps under
    ``headway_s`` of headway: the objective's own threshold).
    """
    lines = [f"Episode: {ep.duration_s:.0f} s, {ep.lanes_count} lanes, start "
             f"{_lane_name(ep.start_lane, ep.lanes_count)} at {mph(ep.start_speed)} mph."]
    for f in ep.facts:
        if f.crashed:
            lines.append(f"{clock(f.time_s)} collision")
        elif f.lane_change is not None:
            lines.append(f"{clock(f.time_s)} {'smooth' if f.change_safe else 'unsafe'} lane "
                         f"change {f.lane_change.lower()}")
    minutes = ep.duration_s / 60.0
    rate = ep.lane_changes / minutes if minutes > 0 else 0.0
    t = ep.collision_time_s
    run = ep.longest_close_run(headway_s)
    lines.append(
        f"Summary: {'collision at ' + clock(t) if t is not None else 'no collision'}; "
        f"{ep.lane_changes} lane change{'' if ep.lane_changes == 1 else 's'} ({rate:.1f} per "
        f"minute); mean speed {mph(ep.mean_speed)} mph; headway under {headway_s:g} s for "
        f"{run} step{'' if run == 1 else 's'} in a row at most.")
    return "\n".join(lines)


def describe_episode_marked(ep: Episode, min_headway_s: float = 1.0, max_close_steps: int = 2,
                            max_lane_changes_per_min: float = 4.0, min_mean_speed_mph: float = 0.0,
                            allow_collision: bool = False) -> str:
    """The compact rho3 with each sum set against the objective's own limit, marked ``ok`` or
    ``over``/``under``: what the bundled judge reads (as the student decision prompts mark each
    action safe or unsafe by the style's headways)."""
    head = describe_episode_compact(ep, min_headway_s).splitlines()[:-1]
    minutes = ep.duration_s / 60.0
    rate = ep.lane_changes / minutes if minutes > 0 else 0.0
    run = ep.longest_close_run(min_headway_s)
    speed = ep.mean_speed * MPS_TO_MPH  # one decimal: 45.6 is under a minimum of 46
    t = ep.collision_time_s
    crash = "none (ok)" if t is None else \
        f"at {clock(t)} ({'allowed' if allow_collision else 'not allowed'})"
    checks = [
        f"collision {crash}",
        f"lane changes {rate:.1f} per minute, limit {max_lane_changes_per_min:g} "
        f"({'ok' if rate <= max_lane_changes_per_min else 'over'})",
        f"mean speed {speed:.1f} mph, minimum {min_mean_speed_mph:g} "
        f"({'ok' if speed >= min_mean_speed_mph else 'under'})",
        f"headway under {min_headway_s:g} s for {run} step{'' if run == 1 else 's'} in a row, "
        f"limit {max_close_steps} ({'ok' if run <= max_close_steps else 'over'})",
    ]
    return "\n".join([*head, "Checks: " + "; ".join(checks) + "."])
