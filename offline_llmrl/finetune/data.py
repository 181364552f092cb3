"""Training data for the LoRA adapter: states, the teachers that label them, and the examples.

Each example is rendered exactly as the llama backend renders it (chat template plus the
grammar's pre-filled JSON prefix), so the loss falls only on the tokens the backend generates:
the action name and the closing ``"}``.
"""

from __future__ import annotations

import random
import warnings
from contextlib import closing
from dataclasses import dataclass
from typing import Any, TypeVar

from offline_llmrl.actions import ACTIONS, env_action_index
from offline_llmrl.backends import REGISTRY, RULE_BACKENDS, backend_class, backend_from_name
from offline_llmrl.backends.rules import STYLES, rank
from offline_llmrl.cache import CachedBackend, DecisionCache
from offline_llmrl.decision import answer_grammar
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.paths import cache_path
from offline_llmrl.probe import random_action, sample_states, varied_episodes
from offline_llmrl.prompts import (
    ADAPTER_PREFIX,
    ADAPTER_RENAMED,
    PromptTemplate,
    current_name,
    paper_variant,
)
from offline_llmrl.scene import Scene

# The adapter prompt variants the adapter is trained on, with the style their variant.yml names;
# the style sentence is the only part of the prompt that differs, so the adapter has to read it.
ADAPTER_VARIANTS: dict[str, str] = {
    "adapter-default": "default",
    "adapter-conservative": "conservative",
    "adapter-aggressive": "aggressive",
    # the same styles with look-ahead marks (teacher: --teacher lookahead)
    "adapter-lookahead-default": "default",
    "adapter-lookahead-conservative": "conservative",
    "adapter-lookahead-aggressive": "aggressive",
}
HOLDOUT_SEED = 7919  # fresh rollouts for the shipped adapter's check, disjoint from training seeds
TEACHERS = tuple(REGISTRY)  # any backend that decides can teach
TEACHER_PROMPTS = ("adapter", "paper")
RENAMED_TEACHER_PROMPTS = {"student": "adapter"}  # old names, read until the next release


T = TypeVar("T")  # a state, or a judged episode: what a split keeps whole


class FinetuneError(OfflineLLMRLError):
    pass


def variant_for(style: str) -> str:
    """``conservative`` -> ``adapter-conservative``; a variant name passes through (an old
    one, ``student-conservative``, as its new name, with a ``DeprecationWarning``)."""
    name = current_name(style) if style in ADAPTER_RENAMED else style
    name = name if name.startswith(ADAPTER_PREFIX) else f"{ADAPTER_PREFIX}{name}"
    if name not in ADAPTER_VARIANTS:
        raise FinetuneError(f"unknown style {style!r}; choose from "
                            f"{', '.join(s.removeprefix(ADAPTER_PREFIX) for s in ADAPTER_VARIANTS)}")
    return name


def teacher_style(variant: str) -> str:
    """The rules style a prompt variant asks for (its ``variant.yml`` ``style:``, else its name)."""
    style = PromptTemplate.load(variant).style
    return style if style in STYLES else "default"


def rules_rollout_states(n: int, seed: int = 0, env_id: str = "highway-fast-v0",
                         max_steps: int = 30, epsilon: float = 0.2) -> list[Scene]:
    """Scenes along rollouts driven by the rules teacher itself (mostly), one per step.

    A rules policy keeps up with traffic, so blocked lanes and close leaders show up more often
    than under random actions; epsilon-random steps keep the states varied.
    """
    rng = random.Random(seed)
    scenes: list[Scene] = []
    with closing(varied_episodes(rng, env_id)) as episodes:
        for env in episodes:
            if len(scenes) >= n:
                break
            headways = STYLES[rng.choice(("default", "conservative", "aggressive"))]
            for _ in range(max_steps):
                scene = Scene.from_env(env)
                scenes.append(scene)
                if len(scenes) >= n:
                    break
                action = (random_action(rng, env) if rng.random() < epsilon
                          else env_action_index(env)[rank(scene, headways)[0]])
                _, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    break
    return scenes


def collect_states(n: int, seed: int = 0, env_id: str = "highway-fast-v0") -> list[Scene]:
    """Half random-rollout states (the probe's sampler), half rules-driven rollout states."""
    half = n // 2
    return (sample_states(half, seed, env_id=env_id)
            + rules_rollout_states(n - half, seed + 1, env_id=env_id))


def collect_mixed_states(n: int, envs: list[str], seed: int = 0) -> list[tuple[str, Scene]]:
    """``n`` states shared out over ``envs`` as evenly as whole numbers allow (the first ones
    take the remainder), each ``collect_states`` of its env and tagged with it; each env's
    rollouts are seeded apart (``seed + 1000 * k``)."""
    if not envs:
        raise FinetuneError("--envs: name at least one env")
    out: list[tuple[str, Scene]] = []
    for k, env_id in enumerate(envs):
        share = n // len(envs) + (k < n % len(envs))
        out += [(env_id, s) for s in collect_states(share, seed + 1000 * k, env_id)]
    return out


def split_states(scenes: list[T], holdout: float, seed: int = 0) -> tuple[list[T], list[T]]:
    """``(train, held_out)`` by state: every style's copy of a state falls on the same side."""
    idx = list(range(len(scenes)))
    random.Random(seed).shuffle(idx)
    k = int(round(holdout * len(scenes)))
    return [scenes[i] for i in idx[k:]], [scenes[i] for i in idx[:k]]


@dataclass
class Example:
    context: str  # chat prompt plus the pre-filled prefix, as the llama backend sends it
    answer: str  # what the backend generates: the action and the closing quote and brace
    variant: str
    action: str


def prefill_for(allowed: tuple[str, ...]) -> str:
    return answer_grammar("one", allowed)[0]


class Reprompted:
    """A teacher that reads its own prompt variant of the adapter prompt's scene and last
    action."""

    def __init__(self, backend: Any, template: PromptTemplate) -> None:
        self.backend, self.template = backend, template
        self.name = getattr(backend, "name", "teacher")
        self.model_id = f"{getattr(backend, 'model_id', self.name)}@{template.name}"

    def decide(self, request: Any) -> Any:
        return self.backend.decide(
            self.template.render(request.scene, request.last_action, request.mode))


def make_teachers(variants: list[str], teacher: str = "rules", prompt: str | None = None,
                  options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Each adapter prompt variant's teacher.

    ``rules`` or ``lookahead``: that backend in the variant's style, on the adapter prompt
    (they read the scene, not the text). Any other
    backend (one instance, its answers cached like a training run's) reads ``prompt``:
    ``paper`` (default), the paper-length variant of the same style (``paper`` for the
    default style, ``conservative``, ``aggressive``), which a capable model reads best; or
    ``adapter``, the adapter's own compact prompt (``student`` before, read as ``adapter``
    with a ``DeprecationWarning`` until the next release).
    """
    if teacher not in TEACHERS:
        raise FinetuneError(f"unknown teacher {teacher!r}; choose from {', '.join(TEACHERS)}")
    if teacher in RULE_BACKENDS:
        return {v: backend_class(teacher)(style=teacher_style(v)) for v in variants}
    prompt = prompt or "paper"
    if prompt in RENAMED_TEACHER_PROMPTS:
        new = RENAMED_TEACHER_PROMPTS[prompt]
        warnings.warn(f"the teacher prompt {prompt!r} is now called {new!r}; {prompt!r} is read "
                      f"as {new!r} until the next release", DeprecationWarning, stacklevel=2)
        prompt = new
    if prompt not in TEACHER_PROMPTS:
        raise FinetuneError(f"unknown teacher prompt {prompt!r}; choose from "
                            f"{', '.join(TEACHER_PROMPTS)}")
    backend = CachedBackend(backend_from_name(teacher, **(options or {})), DecisionCache(cache_path()))
    if prompt == "adapter":
        return dict.fromkeys(variants, backend)
    return {v: Reprompted(backend, PromptTemplate.load(paper_variant(teacher_style(v))))
            for v in variants}


def env_action_names(env_id: str) -> tuple[str, ...]:
    """The meta-actions ``env_id`` acts with, in ``ACTIONS`` order (intersection-v0: IDLE,
    FASTER, SLOWER)."""
    from offline_llmrl.actions import env_actions
    from offline_llmrl.env import make_raw_env

    env = make_raw_env(env_id)
    try:
        names = set(env_actions(env).values())
    finally:
        env.close()
    return tuple(a for a in ACTIONS if a in names)


def build_examples(scenes: list[Scene], variants: list[str], format_chat: Any,
                   seed: int = 0, teachers: dict[str, Any] | None = None,
                   cap: int | None = None, actions: list[tuple[str, ...]] | None = None
                   ) -> list[Example]:
    """One example per state and variant, the teacher's best action as the target; answers the
    teacher marks invalid (a failed or unreadable call) are left out. ``cap``: at most this many
    examples of one variant and target (a seeded draw keeps which), so that a large state sample
    adds the rare targets (lane changes) without as many steps on the common ones. ``actions``:
    each scene's env's own actions (``env_action_names``), which the previous action the prompt
    names is drawn from; None: the five of the lane-changing envs."""
    rng = random.Random(seed)
    templates = {v: PromptTemplate.load(v) for v in variants}
    teachers = teachers or make_teachers(variants)
    out, seen = [], set()
    for k, scene in enumerate(scenes):
        # the last action varies as in a rollout, among the env's own; IDLE is the
        # start-of-episode value
        last = rng.choice((actions[k] if actions else ACTIONS) + ("IDLE",))
        for v in variants:
            request = templates[v].render(scene, last)
            decision = teachers[v].decide(request)
            best = decision.best
            if not decision.valid or best not in request.allowed:
                continue
            context = format_chat(request.messages) + prefill_for(request.allowed)
            # the compact scene is coarse, so many states render alike; a repeat costs a step
            if (context, best) in seen:
                continue
            seen.add((context, best))
            out.append(Example(context=context, answer=best + '"}', variant=v, action=best))
    return out if cap is None else cap_examples(out, cap, seed)


def cap_examples(examples: list[Example], cap: int, seed: int = 0) -> list[Example]:
    """At most ``cap`` examples per (variant, target), drawn with ``seed``; order kept."""
    if cap < 1:
        raise FinetuneError(f"cap {cap}: keep at least one example per target (--cap 1 or more)")
    by_key: dict[tuple[str, str], list[int]] = {}
    for i, ex in enumerate(examples):
        by_key.setdefault((ex.variant, ex.action), []).append(i)
    rng = random.Random(seed)
    keep = set()
    for idx in by_key.values():
        keep.update(idx if len(idx) <= cap else rng.sample(idx, cap))
    return [ex for i, ex in enumerate(examples) if i in keep]
