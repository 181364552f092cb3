"""Prompt templates from ``prompts/<variant>/`` and the scene as text.

The fixed part (system prefix, traffic rules, cautions, answer format) is rendered first
and the dynamic part (last action, scene, available actions) last, so a backend that keeps
its KV cache reuses the whole fixed prefix from one call to the next.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

from offline_llmrl.actions import ACTION_TEXT
from offline_llmrl.decision import DecisionRequest
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.paths import data_dir
from offline_llmrl.projection import (
    GIVES_UP,
    KEEPS,
    LEVELS,
    ROUTE_STEP_S,
    STYLE_HORIZONS,
    Horizon,
    horizon_for,
    rank_projections,
    route_key,
    toward,
)
from offline_llmrl.scene import (
    DEFAULT_HEADWAYS,
    STYLE_HEADWAYS,
    Crossing,
    Headways,
    LaneView,
    Neighbour,
    Route,
    Scene,
    arrival_times,
    crossing_clear,
    describe_goal,
    room,
    safe_actions,
    safety_with,
    target_room,
)

PARTS = ("system", "rules", "cautions", "format_one", "format_two", "last_action", "examples")
OPTIONAL_PARTS = {"examples"}  # worked examples in the cached prefix; most variants have none
SCENE_FORMATS = ("paper", "compact", "lookahead")
PLACEHOLDERS = {"last_action", "last_action_text"}
_PLACEHOLDER = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")
BASE = "paper"  # the paper's prompt: every part a variant lacks comes from it
BASE_STYLE = "default"  # the driving style the paper's prompt asks for (the rules' default)
ADAPTER_PREFIX = "adapter-"  # the compact prompts the shipped LoRA adapters learned
ADAPTER_STYLES = ("default", "conservative", "aggressive", "lookahead-default",
                  "lookahead-conservative", "lookahead-aggressive")
# the adapter prompts' names before they were ``adapter-*``: reward students and reports were
# made under them, so a student's identity keeps the old name (``identity_name``)
ADAPTER_RENAMED = {f"student-{s}": f"{ADAPTER_PREFIX}{s}" for s in ADAPTER_STYLES}
# old variant names, still read (with a DeprecationWarning) until the next release
RENAMED = {"default": BASE, **ADAPTER_RENAMED}
IDENTITY_NAMES = {new: old for old, new in ADAPTER_RENAMED.items()}


class PromptError(OfflineLLMRLError):
    """A prompt file that cannot be used; the message names the file and line."""


def current_name(name: str) -> str:
    """``name``, or the new name of a renamed variant (``default`` -> ``paper``,
    ``student-<style>`` -> ``adapter-<style>``), with a one-line ``DeprecationWarning``."""
    new = RENAMED.get(name)
    if new is None:
        return name
    warnings.warn(f"the prompt variant {name!r} is now called {new!r}; {name!r} is read as "
                  f"{new!r} until the next release", DeprecationWarning, stacklevel=3)
    return new


def paper_variant(style: str) -> str:
    """The paper-length variant of a driving style: ``paper`` for the default style, else the
    style's own folder (``conservative``, ``aggressive``, ``refined``)."""
    return BASE if style == BASE_STYLE else style


def variants() -> list[str]:
    """The shipped variants' names; a folder left under a renamed variant's old name (an
    older installation's) is not one of them: the old name reads as the new."""
    root = data_dir("prompts")
    return sorted(p.name for p in root.iterdir()
                  if p.is_dir() and p.name != "proxy" and p.name not in RENAMED)


@dataclass(frozen=True)
class PromptTemplate:
    name: str
    parts: dict[str, str]
    scene_format: str = "paper"  # paper: the paper's sections; compact: a few lines, for small models
    style: str = "default"  # the driving style it asks for: the rules teacher's profile

    @classmethod
    def load(cls, name_or_dir: str | Path = BASE, scene_format: str | None = None
             ) -> PromptTemplate:
        """A named variant, or a folder; files a variant lacks come from its ``extends`` variant
        (``variant.yml``), else from ``paper`` (the paper's prompt; ``default`` before)."""
        root = data_dir("prompts")
        path = Path(name_or_dir)
        if not path.is_dir():
            name_or_dir = current_name(str(name_or_dir))
            if name_or_dir not in variants():
                raise PromptError(
                    f"unknown prompt variant {str(name_or_dir)!r}; "
                    f"choose one of {', '.join(variants())} or give a folder"
                )
            path = root / str(name_or_dir)
        settings = _settings(path)
        chain = [path]
        parent = settings.get("extends")
        while parent:
            parent = current_name(str(parent))
            chain.append(root / parent)
            parent = _settings(root / parent).get("extends")
        chain.append(root / BASE)
        parts: dict[str, str] = {}
        for part in PARTS:
            f = next((d / f"{part}.txt" for d in chain if (d / f"{part}.txt").exists()), None)
            if f is None and part in OPTIONAL_PARTS:
                parts[part] = ""
                continue
            text = f.read_text(encoding="utf-8")
            _check(text, f, allowed=PLACEHOLDERS if part == "last_action" else set())
            parts[part] = text.strip()
        fmt = scene_format or next(
            (_settings(d).get("scene") for d in chain if _settings(d).get("scene")), "paper")
        if fmt not in SCENE_FORMATS:
            raise PromptError(f"{path / 'variant.yml'}:1: scene must be one of "
                              f"{', '.join(SCENE_FORMATS)}, got {fmt!r}")
        # the style named in variant.yml (its own or a variant's it extends), else the folder's
        # name; the paper's prompt keeps the default style it had under its old name
        style = next((_settings(d).get("style") for d in chain[:-1] if _settings(d).get("style")),
                     BASE_STYLE if path.resolve() == (root / BASE).resolve() else path.name)
        return cls(name=path.name, parts=parts, scene_format=fmt, style=str(style))

    @property
    def identity_name(self) -> str:
        """The name a reward student of this prompt is fitted and found under
        (``rewards.amortized.student_identity``): the name itself, or for an adapter prompt
        the one it had when the shipped students were fitted (``student-<style>``), so the old
        name and the new find the same student."""
        return IDENTITY_NAMES.get(self.name, self.name)

    @property
    def headways(self) -> Headways:
        """The style's headways: the compact scene marks each action's safety with them."""
        return STYLE_HEADWAYS.get(self.style, DEFAULT_HEADWAYS)

    @property
    def horizon(self) -> Horizon:
        """The style's look-ahead: the ``lookahead`` scene marks each action with it."""
        return STYLE_HORIZONS.get(self.style, Horizon())

    def scene_text(self, scene: Scene) -> list[str]:
        if self.scene_format == "paper":
            return ["Here is the current scenario:\n" + describe(scene), available_actions_text(scene)]
        if self.scene_format == "lookahead":
            return [describe_lookahead(scene, self.horizon)]
        return [describe_compact(scene, self.headways)]

    def fixed_prefix(self, mode: str) -> str:
        fmt = self.parts["format_two" if mode == "two" else "format_one"]
        fixed = [self.parts["system"], self.parts["rules"], self.parts["cautions"], fmt,
                 self.parts["examples"]]
        return "\n\n".join(p for p in fixed if p)

    def render(self, scene: Scene, last_action: str | None, mode: str = "one") -> DecisionRequest:
        system = self.fixed_prefix(mode)
        last = last_action or "IDLE"
        user = "\n\n".join(
            [
                _fill(self.parts["last_action"],
                      {"last_action": last, "last_action_text": ACTION_TEXT[last]}),
            ]
            + self.scene_text(scene)
        )
        messages = [{"role": "system", "content": system}, {"role": "user", "content": user}]
        return DecisionRequest(messages=messages, scene=scene, mode=mode, variant=self.name,
                               prefix_chars=len(system), last_action=last)


def _settings(folder: Path) -> dict:
    f = folder / "variant.yml"
    if not f.exists():
        return {}
    import yaml

    try:
        data = yaml.safe_load(f.read_text()) or {}
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        raise PromptError(f"{f}:{mark.line + 1 if mark else 1}: not valid YAML") from None
    if not isinstance(data, dict):
        raise PromptError(f"{f}:1: expected keys such as `extends:` and `scene:`")
    return data


def _check(text: str, path: Path, allowed: set[str]) -> None:
    for lineno, line in enumerate(text.splitlines(), 1):
        for m in _PLACEHOLDER.finditer(line):
            if m.group(1) not in allowed:
                known = ", ".join(sorted(allowed)) or "none in this file"
                raise PromptError(
                    f"{path}:{lineno}: unknown placeholder {{{{{m.group(1)}}}}} (known: {known})")
        rest = _PLACEHOLDER.sub("", line)
        if "{{" in rest or "}}" in rest:
            raise PromptError(f"{path}:{lineno}: unclosed '{{{{' or stray '}}}}' placeholder")
    if not text.strip():
        raise PromptError(f"{path}:1: empty prompt file")


def _fill(text: str, values: dict[str, str]) -> str:
    return _PLACEHOLDER.sub(lambda m: values[m.group(1)], text)


def _lane(i: int | None) -> str:
    return "None" if i is None else f"lane_{i}"


def _vehicle_line(lane: int, nb: Neighbour, where: str, ego_speed: float) -> str:
    if nb.id.startswith("obstacle"):  # a standing object on the road (a ramp's end)
        return f"{nb.id} stands on lane_{lane}, {nb.distance:.1f} m {where} ego car"
    if nb.oncoming:  # closing speed only where it closes: ahead (behind, it drives away)
        closing = f", closing at {ego_speed + nb.speed:.1f}m/s" if where == "in front of" else ""
        return (f"{nb.id} is oncoming at {nb.speed:.1f}m/s on lane_{lane}, {nb.distance:.1f} m "
                f"{where} ego car{closing}")
    return (f"{nb.id} is driving at {nb.speed:.1f}m/s on lane_{lane}, {nb.distance:.1f} m "
            f"{where} ego car")


def describe(scene: Scene) -> str:
    """The scene in the paper's sections."""
    ego, s = scene.ego, scene.safety
    n = len(scene.lanes)
    left = ego.lane - 1 if ego.lane > 0 else None
    right = ego.lane + 1 if ego.lane < n - 1 else None
    lines = [
        "Lane Information:",
        f"- Current Lane: {_lane(ego.lane)}",
        f"- Left Adjacent Lane: {_lane(left)}",
        f"- Right Adjacent Lane: {_lane(right)}",
        f"- Ego car is driving at {ego.speed:.1f}m/s on {_lane(ego.lane)}",
        "",
        "Other Vehicles in all the Lanes:",
    ]
    for lv in scene.lanes:
        found = []
        if lv.ahead:
            found.append(_vehicle_line(lv.index, lv.ahead, "in front of", ego.speed))
        if lv.behind:
            found.append(_vehicle_line(lv.index, lv.behind, "behind", ego.speed))
        elif lv.behind_seen is not None:  # the observation looked only this far behind
            found.append(f"no car within {lv.behind_seen:g} m behind ego car; "
                         "farther behind is not observed")
        if lv.ends_in is not None:
            found.append(f"lane_{lv.index} ends {lv.ends_in:.1f} m in front of ego car")
        if lv.exit_in is not None:
            found.append(f"lane_{lv.index} turns off the road (an exit) {lv.exit_in:.1f} m in "
                         "front of ego car")
        if found:
            lines.append(f"- lane_{lv.index}: " + "; ".join(found))
        else:
            lines.append(f"- lane_{lv.index}: There is no car driving on lane_{lv.index}, "
                         "this lane is safe")
    lines += _junction_lines(scene)
    goal = describe_goal(scene, lambda d: f"{d:.1f} m")
    if goal is not None:
        lines += ["", "Goal:", f"- {goal}"]
    lines += [
        "",
        "Safety Assessment for Lane Changes:",
        f"- Left Lane Change: {_safe_word(s.lane_left)}",
        f"- Right Lane Change: {_safe_word(s.lane_right)}",
        "",
        "Safety Assessment in Current Lane:",
    ]
    lead = scene.current.ahead
    # the crossing named: the first that the ego at its speed meets within the headway
    hazards = [c for c in scene.crossings if not c.gives_way]
    crossing = next((c for c in hazards if not crossing_clear(ego.speed, c)),
                    hazards[0] if hazards else None)
    with_ = (f" with {lead.id}" if lead else f" with crossing {crossing.id}" if crossing
             else " (no car ahead)")
    lines += [
        f"- Acceleration conflict: acceleration is {_safe_word(s.accelerate).lower()}{with_}",
        f"- Keep speed conflict: keep lane with current speed is "
        f"{_safe_word(s.keep_speed).lower()}{with_}",
        f"- Deceleration conflict: deceleration is {_safe_word(s.decelerate).lower()}{with_}",
    ]
    return "\n".join(lines)


_TURN_TEXT = {"straight": "straight on", "left": "turn left", "right": "turn right",
              "u-turn": "turn back"}


def _route_text(r: Route, gap=lambda d: f"{d:.1f} m") -> str:
    """Where the route goes through the junction, with distances written by ``gap``."""
    if r.junction == "roundabout":
        way = f"take exit {r.exit_number} ({_TURN_TEXT[r.turn]})"
    else:
        way = _TURN_TEXT[r.turn]
    where = (f"{r.junction} in {gap(r.enter_in)}" if r.enter_in is not None
             else f"in the {r.junction}")
    text = f"{where}: {way}, leaving it in {gap(r.leave_in)}"
    if r.give_way:
        text += ("; give way to vehicles in the roundabout" if r.junction == "roundabout"
                 else "; give way to the road with priority")
    return text


def _junction_lines(scene: Scene) -> list[str]:
    """The route through the junction and the crossing traffic, where the scene has them."""
    lines: list[str] = []
    if scene.route is not None:
        lines += ["", "Route:", f"- {_route_text(scene.route)}"]
    if scene.crossings:
        lines += ["", "Crossing Traffic:"]
        for c in scene.crossings:
            if c.ahead:
                lines.append(f"- {c.id} drives {c.distance:.1f} m ahead on ego car's route at "
                             f"{c.speed:.1f}m/s")
                continue
            yields = "it gives way to ego car" if c.gives_way else "it does not give way"
            lines.append(f"- {c.id}'s path meets ego car's path {c.distance:.1f} m ahead; {c.id} "
                         f"is {c.their_distance:.1f} m from that point at {c.speed:.1f}m/s; "
                         f"{yields}")
    return lines


def _safe_word(flag: bool | None) -> str:
    return "No such lane" if flag is None else ("Safe" if flag else "Unsafe")


def available_actions_text(scene: Scene) -> str:
    lines = ["Available Actions:", "- You can ONLY use one of the following actions:"]
    lines += [f"{a}--{ACTION_TEXT[a]};" for a in scene.available_actions]
    return "\n".join(lines)


_GAPS = ((20.0, "under 20 m"), (40.0, "20-40 m"), (80.0, "40-80 m"), (float("inf"), "over 80 m"))


def _gap(d: float) -> str:
    return next(label for limit, label in _GAPS if d < limit)


def _relative(nb: Neighbour, v_ego: float) -> str:
    if nb.oncoming:
        return "oncoming"
    v_other = nb.speed
    if v_other < v_ego - 1.0:
        return "slower"
    return "faster" if v_other > v_ego + 1.0 else "same speed"


def describe_compact(scene: Scene, headways: Headways = DEFAULT_HEADWAYS) -> str:
    """A few lines: ego, the lanes next to it in coarse words, each action's safety beside it.

    Gaps fall into four bands and speeds round to 5 m/s, so that scenes alike in what matters
    render to identical bytes, which the decision cache then answers without the model. Safety
    is judged with the prompt style's ``headways`` (a conservative prompt marks more actions
    unsafe), and a lane change whose lane has more free road ahead than the ego's is marked
    "more room" ("most room" for the freer of two): with the marks, the text carries everything
    the rules decide on.
    """
    ego = scene.ego
    lines = _compact_lanes(scene)
    safe = safe_actions(scene, safety_with(scene, headways))
    here = room(scene, ego.lane)
    freer = {a: target_room(scene, a) for a in ("LANE_LEFT", "LANE_RIGHT") if a in safe}
    freer = {a: r for a, r in freer.items() if r > here}
    marks = []
    for a in scene.available_actions:
        mark = "safe" if safe[a] else "unsafe"
        if a in freer:
            mark += ", most room" if len(freer) == 2 and freer[a] > min(freer.values()) else (
                ", more room")
        marks.append(f"{a} ({mark})")
    lines.append("Actions: " + ", ".join(marks) + ".")
    return "\n".join(lines)


def describe_lookahead(scene: Scene, horizon: Horizon = Horizon()) -> str:
    """The compact lanes, then each action marked with what a projection ``horizon.seconds``
    ahead shows (clear, tight, very tight, crash; see ``projection``), and the freer of two
    lane changes marked "more room": the marks carry the whole of the look-ahead's decision.
    Where every action crashes, each crash names when ("crash in 1.5 s"): the look-ahead then
    takes the latest, which the bare marks would not say. Where the scene has a goal (an exit,
    the roundabout's exit road, the intersection's far side, the merge's end) each action also
    says what it does to it: "on route", "late for the goal by 0.5 s", "gives up the goal",
    a lane change away from the goal's side says so ("away from the goal", also where the goal
    is out of reach and the route marks say nothing), and a last line (``ROUTE_RULE``) says how
    the look-ahead ranks them then."""
    lines = _compact_lanes(scene)
    ranked = {p.action: p for p in rank_projections(scene, horizon)}
    changes = {a: target_room(scene, a) for a in ("LANE_LEFT", "LANE_RIGHT") if a in ranked}
    all_crash = all(p.crashes for p in ranked.values())
    routes = ({a: route_key(scene, a) for a in ranked} if scene.goal is not None else {})
    if routes and all(c == GIVES_UP for c, _ in routes.values()):
        routes = {}  # the goal out of reach whatever the ego does: the marks say nothing of it
    marks = []
    for a in scene.available_actions:
        mark = LEVELS[ranked[a].level]
        if all_crash:
            mark += f" in {round(ranked[a].crash_s, 2):g} s"
        if a in routes:
            cost, late = routes[a]
            mark += (", on route" if cost == KEEPS else ", gives up the goal" if cost == GIVES_UP
                     else f", late for the goal by {late * ROUTE_STEP_S:g} s")
        if scene.goal is not None and toward(scene, a) < 0:
            mark += ", away from the goal"
        if len(changes) == 2 and a in changes and changes[a] > min(changes.values()):
            mark += ", more room"
        marks.append(f"{a} ({mark})")
    seconds = horizon_for(scene, horizon).seconds  # longer where crossing traffic is
    lines.append(f"Actions, {seconds:g} s ahead: " + ", ".join(marks) + ".")
    if scene.goal is not None:  # hopeless too: a lane change away from it still ranks last
        lines.append(ROUTE_RULE)
    return "\n".join(lines)


# The look-ahead's order where the scene has a goal (``projection.rank_projections``), said
# where the marks say the route: the prompts' "How to decide" is the order without one.
ROUTE_RULE = ("With the goal: of the actions not marked crash, on route first, then the least "
              "late, then gives up the goal; then the best mark; an action marked away from the "
              "goal after the others.")


def _compact_lanes(scene: Scene) -> list[str]:
    """The ego line and one line per lane next to it, in coarse words."""
    ego = scene.ego
    lines = [f"Ego: lane_{ego.lane} of {len(scene.lanes)} lanes (lane_0 is leftmost), "
             f"speed {int(5 * round(ego.speed / 5))} m/s."]
    for label, idx in (("Own lane", ego.lane), ("Left lane", ego.lane - 1),
                       ("Right lane", ego.lane + 1)):
        lv = scene.lane(idx)
        if lv is None:
            continue
        parts = [f"car {_gap(lv.ahead.distance)} ahead, {_relative(lv.ahead, ego.speed)}"
                 if lv.ahead else "no car ahead"]
        if lv.ends_in is not None:
            parts.insert(0, f"lane ends in {_gap(lv.ends_in)}")
        if lv.exit_in is not None:
            parts.insert(0, f"exit lane, leaves the road in {_gap(lv.exit_in)}")
        if idx != ego.lane:
            parts.append(f"car {_gap(lv.behind.distance)} behind, "
                         f"{_relative(lv.behind, ego.speed)}" if lv.behind
                         else _nobody_behind(lv))
        lines.append(f"{label}: {'; '.join(parts)}.")
    if scene.route is not None:
        lines.append(f"Route: {_route_text(scene.route, _gap)}.")
    goal = describe_goal(scene, _gap)
    if goal is not None:
        lines.append(f"Goal: {goal}.")
    hazards = [c for c in scene.crossings if not c.gives_way]
    for c in hazards[:COMPACT_CROSSINGS]:
        if c.ahead:
            lines.append(f"Crossing: car {_gap(c.distance)} ahead on your route, "
                         f"{_relative(Neighbour(c.id, c.distance, c.speed), ego.speed)}.")
        else:
            lines.append(f"Crossing: a car meets your path {_gap(c.distance)} ahead, "
                         f"{_arrival(c, ego.speed)}.")
    return lines


COMPACT_CROSSINGS = 2  # the compact scene names the nearest crossings that do not give way


def _arrival(c: Crossing, v_ego: float) -> str:
    """When the crossing car reaches the meeting point, against the ego at its speed: within
    the lane-change headway of it is "with you"."""
    t_ego, t_them = arrival_times(v_ego, c)
    if abs(t_them - t_ego) < DEFAULT_HEADWAYS.lane_change:
        return "reaching it about when you do"
    return "reaching it before you" if t_them < t_ego else "reaching it after you"


def _nobody_behind(lv: LaneView) -> str:
    """No car behind, or, where the scene came from an observation that looks only a few
    metres back, no car within that distance: no prompt claims a lane clear behind unseen."""
    if lv.behind_seen is None:
        return "no car behind"
    return f"no car within {lv.behind_seen:g} m behind (not observed farther)"
