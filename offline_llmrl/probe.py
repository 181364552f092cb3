"""How meaningful are a backend's decisions? Agreement with the rules backend on varied states."""

from __future__ import annotations

import math
import random
import statistics
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import closing
from typing import Any

from offline_llmrl.actions import ACTIONS, env_action_index, env_actions
from offline_llmrl.backends.rules import RulesBackend
from offline_llmrl.env import default_config, make_raw_env
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.scene import Scene

LANE_COUNTS = (2, 3, 4, 5)
DENSITIES = (1.0, 1.5, 2.0)


def varied_episodes(rng: random.Random, env_id: str = "highway-fast-v0") -> Iterator[Any]:
    """Freshly reset envs, one per episode, over several lane counts and densities; the envs
    close when the generator does."""
    envs: dict[tuple[int, float], Any] = {}
    takes = default_config(env_id)  # a junction's road has no lane count or density to vary
    try:
        while True:
            key = (rng.choice(LANE_COUNTS), rng.choice(DENSITIES))
            if key not in envs:
                config = {k: v for k, v in (("lanes_count", key[0]), ("vehicles_density", key[1]))
                          if k in takes}
                envs[key] = make_raw_env(env_id, config)
            env = envs[key]
            env.reset(seed=rng.randrange(1 << 30))
            yield env
    finally:
        for env in envs.values():
            env.close()


def random_action(rng: random.Random, env: Any) -> int:
    """One of the env's own action indices, drawn by ``rng`` (the five of a lane-changing env
    draw as ``rng.randrange(5)`` does)."""
    keys = sorted(env_actions(env))
    return keys[rng.randrange(len(keys))]


def sample_states(n: int, seed: int = 0, env_id: str = "highway-fast-v0",
                  max_steps: int = 12) -> list[Scene]:
    """``n`` scenes from seeded random rollouts over several lane counts and densities.

    Rollouts (not only fresh resets) so that blocked lanes and close leaders show up.
    """
    rng = random.Random(seed)
    scenes: list[Scene] = []
    with closing(varied_episodes(rng, env_id)) as episodes:
        for env in episodes:
            if len(scenes) >= n:
                break
            for _ in range(rng.randrange(max_steps)):
                _, _, term, trunc, _ = env.step(random_action(rng, env))
                if term or trunc:
                    break
            else:
                scenes.append(Scene.from_env(env))
    return scenes


def rollout_scenes(n: int, seed: int = 0, env_id: str = "highway-fast-v0",
                   config: dict[str, Any] | None = None) -> list[tuple[Scene, str]]:
    """``n`` consecutive scenes of random-action episodes on one road, each with the action
    taken just before it (``IDLE`` after a reset): states as a training run meets them."""
    rng = random.Random(seed)
    env = make_raw_env(env_id, {"duration": 20, **(config or {})})
    env.reset(seed=seed)
    out: list[tuple[Scene, str]] = []
    index = env_action_index(env)  # the env's own actions (highway's five, in ACTIONS order)
    acts = tuple(index)
    last = "IDLE"
    while len(out) < n:
        out.append((Scene.from_env(env), last))
        last = rng.choice(acts)
        _, _, term, trunc, _ = env.step(index[last])
        if term or trunc:
            env.reset(seed=rng.randrange(1 << 20))
            last = "IDLE"
    env.close()
    return out


def offered_actions(scenes: list[Scene]) -> tuple[str, ...]:
    """The env's own actions (intersection-v0: SLOWER, IDLE, FASTER), as the states offer them,
    in ``ACTIONS`` order: what ``drawn_last`` draws from."""
    offered = {a for scene in scenes for a in scene.available_actions}
    return tuple(a for a in ACTIONS if a in offered) or ACTIONS


def drawn_last(i: int, actions: tuple[str, ...]) -> str:
    """The previous action ``probe`` gives the ``i``-th state: IDLE every third, else the env's
    actions in turn, so that every adapter and teacher reads the same prompts."""
    return actions[i % len(actions)] if i % 3 else "IDLE"


def probe(backend: Any, scenes: list[Scene], template: PromptTemplate,
          teacher: Any | None = None, record: list[tuple[str, str]] | None = None
          ) -> dict[str, Any]:
    """Agreement with ``teacher`` (the rules backend of the template's style), the confusion
    matrix (teacher rows, backend columns), each action's share and entropy, latency.
    ``record``, when given, gets each state's ``(answer, teacher's answer)`` in order."""
    teacher = teacher or RulesBackend(style=template.style)
    actions = offered_actions(scenes)
    pairs: list[tuple[str, str]] = []
    answers: Counter[str] = Counter()
    latencies, agree, unavailable = [], 0, 0
    for i, scene in enumerate(scenes):
        request = template.render(scene, drawn_last(i, actions))
        t0 = time.perf_counter()
        d = backend.decide(request)
        latencies.append(time.perf_counter() - t0)
        ref = teacher.decide(request).best
        if record is not None:
            record.append((d.best, ref))
        pairs.append((ref, d.best))
        answers[d.best] += 1
        agree += d.best == ref
        unavailable += d.best not in scene.available_actions
    n = len(scenes)
    seen = set(actions) | {a for pair in pairs for a in pair}
    keys = [a for a in ACTIONS if a in seen]
    confusion = {a: dict.fromkeys(keys, 0) for a in keys}
    for ref, got in pairs:
        confusion[ref][got] += 1
    shares = {a: answers[a] / n for a in keys}
    entropy = -sum(p * math.log2(p) for p in shares.values() if p > 0)
    lat = sorted(latencies)
    return {
        "states": n,
        "agreement": agree / n,
        "action_share": shares,
        "entropy_bits": round(entropy, 4),
        "distinct_actions": sum(1 for p in shares.values() if p > 0),
        "unavailable_answers": unavailable,
        "confusion": confusion,
        "latency_p50_s": statistics.median(lat),
        "latency_p95_s": lat[min(n - 1, int(0.95 * n))],
        "teacher": getattr(teacher, "model_id", "rules"),
        "backend": getattr(backend, "model_id", "?"),
        "prompt": template.name,
        "scene_format": template.scene_format,
    }
