"""Teaching the bundled model to judge: episodes from varied drivers, a teacher's verdict per
objective, and the examples the LoRA learns from (the ``adapter-<objective>`` prompts).

A driver is named ``KIND[-STYLE][@EPSILON]``: ``random``, ``idle``, ``slow``, ``weave``,
``rules-<style>``, ``lookahead-<style>`` or ``cruise-<style>`` (the look-ahead's projections,
but full speed whenever that is not projected very tight), taking a random action with probability
EPSILON. Trained agents join as ``agent:RUN_FOLDER``.
"""

from __future__ import annotations

import json
import random
import statistics
from collections import Counter
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offline_llmrl.actions import ACTION_INDEX
from offline_llmrl.backends.lookahead import LookaheadBackend
from offline_llmrl.backends.rules import STYLES, rank
from offline_llmrl.finetune.data import Example, FinetuneError
from offline_llmrl.probe import varied_episodes
from offline_llmrl.projection import STYLE_HORIZONS, Horizon, rank_projections
from offline_llmrl.rewards.episode import Episode
from offline_llmrl.rewards.judges import JUDGES, Judge, RulesJudge, make_judge
from offline_llmrl.rewards.objectives import Objective
from offline_llmrl.rewards.proxy import ProxyRewardWrapper
from offline_llmrl.scene import Scene

JUDGE_OBJECTIVES = ("conservative", "aggressive")
# what the shipped judge adapter saw: every kind, each style, clean and noisy
TRAIN_DRIVERS = (
    "random", "idle", "slow", "weave",
    *(f"rules-{s}{e}" for s in STYLES for e in ("", "@0.2")),
    *(f"lookahead-{s}{e}" for s in STYLES for e in ("", "@0.1", "@0.3")),
    *(f"cruise-{s}{e}" for s in STYLES for e in ("", "@0.1", "@0.2")),
)
# kinds and noise levels the adapter never saw, for its held-out check (with trained agents)
HELD_OUT_DRIVERS = ("cruise-default@0.4", "lookahead-aggressive@0.5", "rules-conservative@0.5",
                    "weave@0.3")
HELD_OUT_SEED = 104729  # episode seeds for the held-out check, apart from training's
BALANCE = 1.5  # at most this many majority-verdict examples per minority one, per objective

Policy = Callable[[Any], int]


def make_driver(spec: str, env: Any, rng: random.Random) -> Policy:
    """``obs -> action`` for a driver spec, reading the env's scene where it needs one."""
    name, _, eps_text = spec.partition("@")
    try:
        eps = float(eps_text) if eps_text else 0.0
    except ValueError:
        raise FinetuneError(f"driver {spec!r}: epsilon after @ must be a number") from None
    kind, _, style = name.partition("-")
    if kind in ("rules", "lookahead", "cruise") and style not in STYLES:
        raise FinetuneError(f"driver {spec!r}: style must be one of {', '.join(STYLES)}")
    ranker: Callable[[Scene], list[str]]
    if kind == "rules":
        ranker = lambda scene: rank(scene, STYLES[style])  # noqa: E731
    elif kind == "lookahead":
        ranker = LookaheadBackend(style).order
    elif kind == "cruise":
        horizon = STYLE_HORIZONS.get(style, Horizon())

        def ranker(scene: Scene) -> list[str]:
            ps = rank_projections(scene, horizon)
            fast = [p.action for p in ps if p.action == "FASTER" and p.level <= 1]
            return fast + [p.action for p in ps if p.action != "FASTER" or not fast]
    elif kind in ("random", "idle", "slow", "weave"):
        ranker = LookaheadBackend("default").order
    else:
        raise FinetuneError(f"unknown driver {spec!r}; kinds: random, idle, slow, weave, "
                            "rules-<style>, lookahead-<style>, cruise-<style>, agent:RUN")

    def act(_obs: Any) -> int:
        if kind == "random" or rng.random() < eps:
            return rng.randrange(5)
        if kind == "idle":
            return ACTION_INDEX["IDLE"]
        if kind == "slow":
            return ACTION_INDEX["SLOWER" if rng.random() < 0.5 else "IDLE"]
        scene = Scene.from_env(env)
        if kind == "weave" and rng.random() < 0.4:
            sides = [a for a in ("LANE_LEFT", "LANE_RIGHT") if a in scene.available_actions]
            if sides:
                return ACTION_INDEX[rng.choice(sides)]
        return ACTION_INDEX[ranker(scene)[0]]

    return act


@dataclass
class JudgedEpisode:
    driver: str
    seed: int
    episode: Episode
    verdicts: dict[str, bool]  # objective -> the teacher's Yes

    def to_dict(self) -> dict[str, Any]:
        return {"driver": self.driver, "seed": self.seed, "verdicts": self.verdicts,
                "episode": self.episode.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> JudgedEpisode:
        return cls(d["driver"], d["seed"], Episode.from_dict(d["episode"]), dict(d["verdicts"]))


def record_episodes(n: int, seed: int, drivers: tuple[str, ...] | list[str],
                    env_id: str = "highway-fast-v0",
                    agents: dict[str, Policy] | None = None) -> list[tuple[str, int, Episode]]:
    """``n`` episodes, the drivers in turn, over the probe's lane counts and densities.

    ``agents``: trained policies by name, driving the default env config their observations
    were trained on.
    """
    from offline_llmrl.env import make_raw_env

    rng = random.Random(seed)
    specs = list(drivers) + [f"agent:{a}" for a in agents or {}]
    out: list[tuple[str, int, Episode]] = []
    # any judge will do while recording: the verdicts are given afterwards (label_episodes)
    objective = Objective.load(JUDGE_OBJECTIVES[0])
    assert objective.rule is not None
    recorder_judge = RulesJudge(objective.rule, objective.name)
    plain = ProxyRewardWrapper(make_raw_env(env_id), recorder_judge, objective)
    try:
        with closing(varied_episodes(rng, env_id)) as envs:
            for i in range(n):
                spec = specs[i % len(specs)]
                ep_seed = rng.randrange(1 << 30)
                if spec.startswith("agent:"):
                    env, policy = plain, (agents or {})[spec.removeprefix("agent:")]
                else:
                    env = ProxyRewardWrapper(next(envs), recorder_judge, objective)
                    policy = make_driver(spec, env, rng)
                obs, _ = env.reset(seed=ep_seed)
                done = False
                while not done:
                    obs, _, term, trunc, _ = env.step(policy(obs))
                    done = term or trunc
                assert env.episode is not None
                out.append((spec, ep_seed, env.episode))
    finally:
        plain.close()
    return out


def label_episodes(recorded: list[tuple[str, int, Episode]], teacher: str = "rules",
                   objectives: tuple[str, ...] = JUDGE_OBJECTIVES,
                   options: dict[str, Any] | None = None) -> list[JudgedEpisode]:
    """Each episode's verdict under each objective by ``teacher`` (the rules judge, or any
    judging backend reading the objective's own paper-length prompt and timeline)."""
    if teacher not in JUDGES:
        raise FinetuneError(f"unknown judge teacher {teacher!r}; choose from {', '.join(JUDGES)}")
    judges: dict[str, tuple[Judge, Objective]] = {}
    for name in objectives:
        obj = Objective.load(name)
        judges[name] = (make_judge(teacher, obj, options), obj)
    out = []
    for driver, seed, ep in recorded:
        verdicts = {}
        for name, (judge, obj) in judges.items():
            v = judge.judge(ep, obj.messages(obj.episode_text(ep)))
            if not v.valid:
                break
            verdicts[name] = v.yes
        else:
            out.append(JudgedEpisode(driver, seed, ep, verdicts))
    return out


def judge_examples(data: list[JudgedEpisode], format_chat: Callable[[list[dict[str, str]]], str],
                   seed: int = 0, balance: float = BALANCE) -> list[Example]:
    """One example per episode and objective on the ``adapter-<objective>`` prompt, the
    teacher's Yes or No as the target; repeats dropped, the commoner verdict capped at
    ``balance`` times the other, per objective.

    The capped verdict keeps its episodes spread over which rules they break (by the
    objective's rule thresholds, whoever the teacher): a rare near miss, such as an episode
    whose only fault is a mean speed just under the minimum, is kept before the hundredth
    crash, so the judge learns every check and not the commonest one."""
    rng = random.Random(seed)
    out: list[Example] = []
    names = sorted({n for d in data for n in d.verdicts})
    for name in names:
        objective = Objective.load(name)
        taught = objective.adapter()
        rules = RulesJudge(objective.rule) if objective.rule is not None else None
        by_answer: dict[str, dict[tuple[str, ...], list[Example]]] = {"Yes": {}, "No": {}}
        seen: set[str] = set()
        for d in data:
            if name not in d.verdicts:
                continue
            context = format_chat(taught.messages(taught.episode_text(d.episode)))
            if context in seen:
                continue
            seen.add(context)
            answer = "Yes" if d.verdicts[name] else "No"
            kind = tuple(sorted(k for k, _ in rules.broken(d.episode))) if rules else ()
            by_answer[answer].setdefault(kind, []).append(
                Example(context, answer, taught.name, answer))
        sizes = [sum(map(len, groups.values())) for groups in by_answer.values()]
        few = min(sizes)
        cap = max(1, int(few * balance)) if few else None
        for groups in by_answer.values():
            out += _spread(groups, cap, rng)
    rng.shuffle(out)
    return out


def _spread(groups: dict[tuple[str, ...], list[Example]], cap: int | None,
            rng: random.Random) -> list[Example]:
    """Up to ``cap`` examples taken from the groups in turn (all of them without a cap)."""
    pools = [groups[k] for k in sorted(groups)]
    for pool in pools:
        rng.shuffle(pool)
    total = sum(map(len, pools))
    if cap is None or total <= cap:
        return [ex for pool in pools for ex in pool]
    taken: list[Example] = []
    depth = 0
    while len(taken) < cap:
        for pool in pools:
            if depth < len(pool) and len(taken) < cap:
                taken.append(pool[depth])
        depth += 1
    return taken


def evaluate_judge(data: list[JudgedEpisode], judge_for: Callable[[Objective], Judge],
                   objectives: tuple[str, ...] = JUDGE_OBJECTIVES, seed: int = 0
                   ) -> dict[str, Any]:
    """Per objective: agreement with the teacher's verdicts, the answers' shares, latency; and
    the same on a subset where the teacher says Yes and No equally often."""
    res: dict[str, Any] = {}
    for name in objectives:
        obj = Objective.load(name).adapter()
        judge = judge_for(obj)
        rows = [d for d in data if name in d.verdicts]
        got, lat, invalid = [], [], 0
        for d in rows:
            v = judge.judge(d.episode, obj.messages(obj.episode_text(d.episode)))
            got.append(v.yes)
            lat.append(v.latency_s)
            invalid += not v.valid
        teacher = [d.verdicts[name] for d in rows]
        yes_i = [i for i, t in enumerate(teacher) if t]
        no_i = [i for i, t in enumerate(teacher) if not t]
        k = min(len(yes_i), len(no_i))
        rng = random.Random(seed)
        bal = rng.sample(yes_i, k) + rng.sample(no_i, k)
        res[name] = {
            "episodes": len(rows), "prompt": obj.name,
            "agreement": _share(got[i] == teacher[i] for i in range(len(rows))),
            "teacher_yes_share": _share(teacher), "judge_yes_share": _share(got),
            "invalid": invalid,
            "confusion": dict(Counter(f"teacher {'Yes' if t else 'No'} / judge "
                                      f"{'Yes' if g else 'No'}" for t, g in zip(teacher, got,
                                                                               strict=True))),
            "balanced": {"episodes": 2 * k,
                         "agreement": _share(got[i] == teacher[i] for i in bal),
                         "judge_yes_share": _share(got[i] for i in bal)},
            "latency_mean_s": round(statistics.fmean(lat), 4) if lat else None,
            "latency_p50_s": round(statistics.median(lat), 4) if lat else None,
            "latency_max_s": round(max(lat), 4) if lat else None,
            "by_driver": _by_driver(rows, got, name),
        }
    return res


def _share(xs: Any) -> float | None:
    xs = list(xs)
    return round(sum(bool(x) for x in xs) / len(xs), 4) if xs else None


def _by_driver(rows: list[JudgedEpisode], got: list[bool], name: str) -> dict[str, Any]:
    out: dict[str, list[int]] = {}
    for d, g in zip(rows, got, strict=True):
        kind = d.driver.split("@")[0]
        n, same = out.get(kind, [0, 0])
        out[kind] = [n + 1, same + (g == d.verdicts[name])]
    return {k: {"episodes": n, "agreement": round(s / n, 4)} for k, (n, s) in sorted(out.items())}


def llama_judge(model: Path, adapter: Path | str, threads: int | None = None
                ) -> Callable[[Objective], Judge]:
    """The bundled-judge factory for ``evaluate_judge``: one model, no cache (so it is timed)."""
    from offline_llmrl.backends.llama import LlamaBackend
    from offline_llmrl.rewards.judges import LLMJudge

    backend = LlamaBackend(model, n_threads=threads, adapter=adapter)
    return lambda obj: LLMJudge(backend, fallback=None)


def save_episodes(data: list[JudgedEpisode], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([d.to_dict() for d in data], separators=(",", ":")))


def load_episodes(path: Path) -> list[JudgedEpisode]:
    return [JudgedEpisode.from_dict(d) for d in json.loads(Path(path).read_text())]
