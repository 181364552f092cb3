"""A deterministic backend that ranks the actions by what happens a few seconds later."""

from __future__ import annotations

import time

from offline_llmrl.backends.base import BackendError
from offline_llmrl.decision import Decision, DecisionRequest
from offline_llmrl.projection import STYLE_HORIZONS, Horizon, rank_projections
from offline_llmrl.scene import Scene


def rank(scene: Scene, horizon: Horizon = Horizon()) -> list[str]:
    """Available actions, best first: no projected crash, then margins, then speed kept."""
    return [p.action for p in rank_projections(scene, horizon)]


class LookaheadBackend:
    """Projects each available action (see ``projection``) and answers the cheapest; needs no
    model. A style sets the horizon and the margins (``projection.STYLE_HORIZONS``)."""

    name = "lookahead"
    options: tuple[str, ...] = ()
    language_model = False

    def __init__(self, style: str = "default") -> None:
        if style not in STYLE_HORIZONS:
            style = "default"
        self.style = style
        self.horizon = STYLE_HORIZONS[style]
        self.model_id = f"lookahead-{style}"

    def decide(self, request: DecisionRequest) -> Decision:
        t0 = time.perf_counter()
        order = rank(request.scene, self.horizon)
        second = order[1] if len(order) > 1 else order[0]
        return Decision(
            best=order[0],
            second=second if request.mode == "two" else None,
            raw=f'{{"decision": "{order[0]}"}}',
            latency_s=time.perf_counter() - t0,
        )

    def complete(self, messages: list[dict[str, str]], grammar: str | None, max_tokens: int) -> str:
        raise BackendError("the lookahead backend writes no text; judge episodes with the rules "
                           "judge (--backend rules) or a model backend (llama, openai, transformers)")
