"""A deterministic backend that decides as the prompt tells a careful driver to."""

from __future__ import annotations

import time

from offline_llmrl.backends.base import BackendError
from offline_llmrl.decision import Decision, DecisionRequest
from offline_llmrl.projection import route_key, toward
from offline_llmrl.scene import (
    DEFAULT_HEADWAYS,
    STYLE_HEADWAYS,
    Headways,
    Scene,
    room,
    safe_actions,
    safety_with,
    target_room,
)

# Style profiles (headways); the compact scene marks safety with the same ones.
STYLES: dict[str, Headways] = STYLE_HEADWAYS


def rank(scene: Scene, headways: Headways = DEFAULT_HEADWAYS, route: bool = True) -> list[str]:
    """Available actions, best first.

    IDLE by default; FASTER when accelerating is safe; a lane change only when the current
    lane is blocked (accelerating is unsafe) and the target lane is safe and freer; SLOWER when
    keeping speed is unsafe. Safe actions always rank above unsafe ones.

    Where the scene has a goal (``Scene.goal``; ``route``: use it), within the safe actions and
    within the unsafe ones, an action that keeps the goal within reach
    (``projection.route_cost``) comes first, a lane change away from the goal's lanes last,
    the order above within each; without one the order above.
    """
    safety = safety_with(scene, headways)
    safe = safe_actions(scene, safety)
    avail = list(scene.available_actions)
    blocked = not safety.accelerate
    lane_changes = sorted(
        (a for a in ("LANE_LEFT", "LANE_RIGHT") if safe.get(a)),
        key=lambda a: -target_room(scene, a),
    )
    room_here = room(scene, scene.ego.lane)
    better_lanes = [a for a in lane_changes if target_room(scene, a) > room_here]
    if not safe.get("IDLE", False):
        preferred = better_lanes + ["SLOWER"] + lane_changes + ["IDLE", "FASTER"]
    elif not blocked:
        preferred = ["FASTER", "IDLE"] + lane_changes + ["SLOWER"]
    else:
        preferred = better_lanes + ["IDLE", "SLOWER"] + lane_changes + ["FASTER"]
    order: list[str] = []
    for a in preferred + ["IDLE", "SLOWER", "FASTER", "LANE_LEFT", "LANE_RIGHT"]:
        if a in avail and a not in order:
            order.append(a)
    # safe first, keeping the preference order within each group
    ranked = [a for a in order if safe.get(a)] + [a for a in order if not safe.get(a)]
    if not route or scene.goal is None:
        return ranked
    cost = {a: route_key(scene, a) for a in ranked}
    return sorted(ranked, key=lambda a: (not safe.get(a), cost[a], toward(scene, a) < 0,
                                         ranked.index(a)))


class RankingBackend:
    """A backend that reads the scene, not the text: ``order(scene)`` ranks the available
    actions, and the answer is its first (and second) in every backend's form. No model, no
    cache, no reward student; it writes no text, so it does not judge."""

    name = "ranking"
    options: tuple[str, ...] = ()
    language_model = False

    def order(self, scene: Scene) -> list[str]:
        raise NotImplementedError

    def decide(self, request: DecisionRequest) -> Decision:
        t0 = time.perf_counter()
        order = self.order(request.scene)
        second = order[1] if len(order) > 1 else order[0]
        return Decision(
            best=order[0],
            second=second if request.mode == "two" else None,
            raw=f'{{"decision": "{order[0]}"}}',
            latency_s=time.perf_counter() - t0,
        )

    def complete(self, messages: list[dict[str, str]], grammar: str | None, max_tokens: int) -> str:
        raise BackendError(f"the {self.name} backend writes no text; judge episodes with the "
                           "rules judge (--backend rules) or a model backend (llama, openai, "
                           "transformers)")


class RulesBackend(RankingBackend):
    """Reads the same request as every backend; needs no model."""

    name = "rules"

    def __init__(self, style: str = "default") -> None:
        if style not in STYLES:
            style = "default"
        self.style = style
        self.headways = STYLES[style]
        self.model_id = f"rules-{style}"

    def order(self, scene: Scene) -> list[str]:
        return rank(scene, self.headways)
