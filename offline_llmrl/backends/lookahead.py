"""A deterministic backend that ranks the actions by what happens a few seconds later."""

from __future__ import annotations

from offline_llmrl.backends.rules import RankingBackend
from offline_llmrl.projection import STYLE_HORIZONS, Horizon, rank_projections
from offline_llmrl.scene import Scene


def rank(scene: Scene, horizon: Horizon = Horizon(), route: bool = True) -> list[str]:
    """Available actions, best first: no projected crash, then (where the scene has a goal,
    and ``route``) keeping the goal within reach, then margins, then speed kept."""
    return [p.action for p in rank_projections(scene, horizon, route)]


class LookaheadBackend(RankingBackend):
    """Projects each available action (see ``projection``) and answers the best; needs no
    model. A style sets the horizon and the margins (``projection.STYLE_HORIZONS``)."""

    name = "lookahead"

    def __init__(self, style: str = "default") -> None:
        if style not in STYLE_HORIZONS:
            style = "default"
        self.style = style
        self.horizon = STYLE_HORIZONS[style]
        self.model_id = f"lookahead-{style}"

    def order(self, scene: Scene) -> list[str]:
        return rank(scene, self.horizon)
