"""The episode-level proxy reward (Kwon et al., "Reward Design with Language Models").

A judge reads rho = rho1 + rho2 + rho3 + rho4: the task, the user's objective with labelled
examples, the episode as text (parser f, ``describe_episode``) and the question, and answers
Yes or No (parser g, ``parse_yes_no``). The verdict is the reward of the episode's last step.
rho1, rho2 and rho4 are files in ``prompts/proxy/<objective>/``; ``rule.yml`` there holds the
thresholds of the transparent rules judge that stands in for the LLM.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import yaml
from stable_baselines3.common.monitor import Monitor

from offline_llmrl.actions import ACTION_NAMES
from offline_llmrl.backends import BackendError
from offline_llmrl.decision import check_grammar
from offline_llmrl.env import EpisodeStats, make_raw_env
from offline_llmrl.paths import data_dir
from offline_llmrl.prompts import PromptError
from offline_llmrl.scene import Scene

JUDGES = ("rules", "llama", "openai")
OBJECTIVE_FILES = ("task", "objective", "question")
GRAMMAR_FILE = "yes_no.gbnf"
MPS_TO_MPH = 2.236936
TAILGATING_S = 1.0  # time headway [s] under which the text says "Tailgating"
CLOSE_S = 2.0  # under which it says "Close Following"; the two-second rule
SPEED_DELTA = 1.0  # [m/s] speed change in one step that the text reports
HARD_BRAKE = 6.0  # [m/s] lost in one step: more than one notch of the 5 m/s speed targets


class ProxyError(PromptError):
    """An objective folder or proxy setting that cannot be used; one line naming the file."""




def time_headway(scene: Scene) -> float | None:
    """Seconds to the car ahead in the ego's lane at the ego's speed; None: nobody ahead."""
    lead = scene.current.ahead
    if lead is None:
        return None
    return lead.distance / max(scene.ego.speed, 0.1)


@dataclass(frozen=True)
class StepFact:
    """One step as the recorder saw it: the scene before the action and after the step."""

    time_s: float  # when the action was taken, from the episode start
    action: str
    lane_before: int
    lane: int
    speed_before: float  # [m/s]
    speed: float  # [m/s], after the step
    headway_s: float | None  # after the step; None: no car ahead
    change_safe: bool | None  # the scene's safety verdict for the lane moved into; None: no move
    crashed: bool
    env_reward: float = 0.0

    @classmethod
    def from_scenes(cls, index: int, dt: float, action: str, before: Scene, after: Scene,
                    env_reward: float = 0.0) -> StepFact:
        change_safe = None
        if after.ego.lane != before.ego.lane:
            flag = (before.safety.lane_left if after.ego.lane < before.ego.lane
                    else before.safety.lane_right)
            change_safe = bool(flag)
        return cls(time_s=index * dt, action=action, lane_before=before.ego.lane,
                   lane=after.ego.lane, speed_before=before.ego.speed, speed=after.ego.speed,
                   headway_s=time_headway(after), change_safe=change_safe,
                   crashed=after.crashed, env_reward=float(env_reward))

    @property
    def lane_change(self) -> str | None:
        if self.lane == self.lane_before:
            return None
        return "Left" if self.lane < self.lane_before else "Right"


@dataclass
class Episode:
    """The recorded facts of one episode; what the judges read."""

    dt: float  # seconds per step (1 / policy_frequency)
    lanes_count: int
    start_lane: int
    start_speed: float
    facts: list[StepFact] = field(default_factory=list)
    terminated: bool = False
    truncated: bool = False

    @property
    def duration_s(self) -> float:
        return len(self.facts) * self.dt

    @property
    def collision(self) -> bool:
        return any(f.crashed for f in self.facts)

    @property
    def collision_time_s(self) -> float | None:
        return next((f.time_s for f in self.facts if f.crashed), None)

    @property
    def lane_changes(self) -> int:
        return sum(f.lane_change is not None for f in self.facts)

    @property
    def mean_speed(self) -> float:
        return sum(f.speed for f in self.facts) / len(self.facts) if self.facts else self.start_speed

    @property
    def min_headway_s(self) -> float | None:
        hs = [f.headway_s for f in self.facts if f.headway_s is not None]
        return min(hs) if hs else None

    def longest_close_run(self, threshold_s: float) -> int:
        """Most consecutive steps with a time headway under ``threshold_s``."""
        best = run = 0
        for f in self.facts:
            run = run + 1 if f.headway_s is not None and f.headway_s < threshold_s else 0
            best = max(best, run)
        return best




def _clock(t: float) -> str:
    s = int(round(t))
    return f"{s // 60}:{s % 60:02d}"


def _mph(v: float) -> int:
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
    return f"{band} ({'min headway' if len(facts) > 1 else 'headway'} {_tenths(h)} s)"


def _tenths(h: float) -> str:
    """Rounded down, so a headway just under a band's limit never reads as the limit."""
    return f"{math.floor(h * 10) / 10:.1f}"


def describe_episode(ep: Episode) -> str:
    """rho3: a timeline of what happened, one line per event, quiet stretches merged.

    ``Time 0:05 - Smooth Lane Change Right - Speed 65 mph - Safe Distance (headway 2.4 s)``
    """
    lines = [f"Episode: {ep.duration_s:.0f} s on a {ep.lanes_count}-lane highway; start in "
             f"{_lane_name(ep.start_lane, ep.lanes_count)} at {_mph(ep.start_speed)} mph."]
    groups: list[list[StepFact]] = []
    for f in ep.facts:
        prev = groups[-1][-1] if groups else None
        # merge only quiet steps that read the same, so every event keeps its own line
        if (prev is not None and _event(f) == "Keep Lane" == _event(prev)
                and _band(f.headway_s) == _band(prev.headway_s) and _mph(f.speed) == _mph(prev.speed)):
            groups[-1].append(f)
        else:
            groups.append([f])
    for g in groups:
        first, last = g[0], g[-1]
        when = _clock(first.time_s) if len(g) == 1 else f"{_clock(first.time_s)}-{_clock(last.time_s)}"
        parts = [f"Time {when}", _event(first), f"Speed {_mph(last.speed)} mph"]
        if not first.crashed:
            parts.append(_headway_text(g))
        lines.append(" - ".join(parts))
    lines.append(_outcome(ep))
    return "\n".join(lines)


def _outcome(ep: Episode) -> str:
    t = ep.collision_time_s
    if t is not None:
        head = f"Outcome: collision at {_clock(t)}"
    elif ep.truncated:
        head = f"Outcome: no collision; drove the full {ep.duration_s:.0f} s"
    else:
        head = f"Outcome: no collision; episode ended at {_clock(ep.duration_s)}"
    n = ep.lane_changes
    h = ep.min_headway_s
    tail = [f"{n} lane change{'' if n == 1 else 's'}", f"mean speed {_mph(ep.mean_speed)} mph",
            "no car ahead" if h is None else f"min headway {_tenths(h)} s"]
    return head + "; " + "; ".join(tail) + "."



_THINK = re.compile(r"<think>.*?</think>", re.S | re.I)
# a leading "No" followed by a lower-case word ("No collisions ...") is a determiner, not an answer
_LEAD = re.compile(r"^[\s*\"'`>#_\-(\[]*(?:(?:final\s+)?(?:answer|verdict)\s*[:\-]?\s*)?"
                   r"[*\"'`_(\[]*(yes|no(?!\s+(?-i:[a-z])))\b", re.I)
_ANSWER_IS = re.compile(r"(?:answer|verdict)\s*(?:is)?\s*[:\-]?\s*[*\"'`_]*(yes|no)\b", re.I)
# a bare yes/no that ends a clause; "no collisions" uses "no" as a determiner, not an answer
_BARE = re.compile(r"\b(yes|no)\b(?=\s*(?:[.!,;:)\]*\"'`]|$))", re.I)
_NEGATED = re.compile(r"\b(?:did\s*not|didn't|does\s*not|doesn't|failed\s+to)\s+(?:adhere|follow)\b",
                      re.I)
_AFFIRMED = re.compile(r"\b(?:adhered|did\s+adhere|does\s+adhere)\b", re.I)


def parse_yes_no(text: str) -> int | None:
    """Parser g: 1 for Yes, 0 for No, None when the answer says neither (or both)."""
    text = _THINK.sub("", text or "").strip()
    lead = _LEAD.match(text)
    if lead:
        return int(lead.group(1).lower() == "yes")
    said = _ANSWER_IS.findall(text)
    if said:
        return int(said[-1].lower() == "yes")
    words = {w.lower() for w in _BARE.findall(text)}
    if len(words) == 1:
        return int(words == {"yes"})
    if words:
        return None
    neg, aff = bool(_NEGATED.search(text)), bool(_AFFIRMED.search(text))
    if neg != aff:
        return int(aff)
    return None




@dataclass(frozen=True)
class RuleThresholds:
    """The rules judge says Yes only when every one of these holds (``rule.yml``)."""

    allow_collision: bool = False
    min_headway_s: float = 1.0  # time headway to the car ahead [s]
    max_close_steps: int = 2  # longest run of consecutive steps under min_headway_s
    max_lane_changes_per_min: float = 4.0
    min_mean_speed_mph: float = 0.0

    @classmethod
    def from_yaml(cls, path: Path) -> RuleThresholds:
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            raise ProxyError(f"{path}:{mark.line + 1 if mark else 1}: not valid YAML") from None
        if not isinstance(data, dict):
            raise ProxyError(f"{path}:1: expected a mapping of rule thresholds")
        known = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ProxyError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join(known)})")
        out: dict[str, Any] = {}
        for key, value in data.items():
            kind = bool if key == "allow_collision" else int if key == "max_close_steps" else float
            if kind is bool and not isinstance(value, bool):
                raise ProxyError(f"{path}: {key} must be true or false, got {value!r}")
            try:
                out[key] = kind(value)
            except (TypeError, ValueError):
                raise ProxyError(f"{path}: {key} must be a number, got {value!r}") from None
        return cls(**out)


def objectives() -> list[str]:
    root = data_dir("prompts") / "proxy"
    return sorted(p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else []


@dataclass(frozen=True)
class Objective:
    """rho1 (task), rho2 (objective with examples), rho4 (question), and the rule thresholds."""

    name: str
    task: str
    objective: str
    question: str
    rule: RuleThresholds | None  # None: the folder has no rule.yml

    @classmethod
    def load(cls, name_or_dir: str | Path = "conservative") -> Objective:
        """A named objective under ``prompts/proxy/``, or a folder with the same files."""
        path = Path(name_or_dir)
        if not path.is_dir():
            if str(name_or_dir) not in objectives():
                raise ProxyError(f"unknown objective {str(name_or_dir)!r}; choose one of "
                                 f"{', '.join(objectives())} or give a folder")
            path = data_dir("prompts") / "proxy" / str(name_or_dir)
        parts = {}
        for part in OBJECTIVE_FILES:
            f = path / f"{part}.txt"
            if not f.exists():
                raise ProxyError(f"{f}: missing; an objective folder needs "
                                 f"{', '.join(p + '.txt' for p in OBJECTIVE_FILES)}")
            text = f.read_text(encoding="utf-8").strip()
            if not text:
                raise ProxyError(f"{f}:1: empty prompt file")
            parts[part] = text
        rule_file = path / "rule.yml"
        rule = RuleThresholds.from_yaml(rule_file) if rule_file.exists() else None
        return cls(name=path.name, rule=rule, **parts)

    def messages(self, episode_text: str) -> list[dict[str, str]]:
        """The chat: fixed rho1 + rho2 first, so a local model reuses its KV cache across calls."""
        return [{"role": "system", "content": f"{self.task}\n\n{self.objective}"},
                {"role": "user", "content": f"{episode_text}\n\n{self.question}"}]


def read_yes_no_grammar(folder: Path | None = None) -> str:
    path = (folder or data_dir("grammars")) / GRAMMAR_FILE
    text = path.read_text(encoding="utf-8")
    check_grammar(text, path)
    return text




@dataclass(frozen=True)
class Verdict:
    yes: bool
    raw: str = ""  # the judge's answer as given (the rules judge: its reasons)
    valid: bool = True  # False: the answer was unreadable or the call failed
    latency_s: float = 0.0
    judge: str = ""

    @property
    def reward(self) -> float:
        return 1.0 if self.yes else 0.0

    @property
    def answer(self) -> str:
        return "Yes" if self.yes else "No"


class Judge(Protocol):
    name: str

    def judge(self, episode: Episode, messages: list[dict[str, str]]) -> Verdict: ...


class RulesJudge:
    """Judges from the recorded facts with the thresholds of ``rule.yml``; no model."""

    def __init__(self, rule: RuleThresholds, objective: str = "") -> None:
        self.rule = rule
        self.name = f"rules-{objective}" if objective else "rules"

    def reasons(self, ep: Episode) -> list[str]:
        """Every rule the episode broke, in words; empty means Yes."""
        r, out = self.rule, []
        if ep.collision and not r.allow_collision:
            out.append(f"collision at {_clock(ep.collision_time_s or 0.0)}")
        run = ep.longest_close_run(r.min_headway_s)
        if run > r.max_close_steps:
            out.append(f"headway under {r.min_headway_s:g} s for {run} steps in a row "
                       f"(at most {r.max_close_steps})")
        minutes = ep.duration_s / 60.0
        rate = ep.lane_changes / minutes if minutes > 0 else 0.0
        if rate > r.max_lane_changes_per_min:
            out.append(f"{ep.lane_changes} lane changes in {ep.duration_s:.0f} s = {rate:.1f}/min "
                       f"(at most {r.max_lane_changes_per_min:g}/min)")
        mph = ep.mean_speed * MPS_TO_MPH
        if mph < r.min_mean_speed_mph:
            out.append(f"mean speed {mph:.0f} mph (at least {r.min_mean_speed_mph:g})")
        return out

    def judge(self, episode: Episode, messages: list[dict[str, str]] | None = None) -> Verdict:
        t0 = time.perf_counter()
        broken = self.reasons(episode)
        raw = "Yes" if not broken else "No: " + "; ".join(broken)
        return Verdict(yes=not broken, raw=raw, latency_s=time.perf_counter() - t0, judge=self.name)


class LlamaJudge:
    """The bundled (or given) GGUF through llama.cpp, answer constrained to Yes | No."""

    name = "llama"

    def __init__(self, model: str | Path | None = None, n_threads: int = 2, n_ctx: int = 2048,
                 seed: int = 0, adapter: str | Path | None = "none") -> None:
        from offline_llmrl.backends.llama import LlamaBackend

        # the shipped adapter was taught driving decisions, not verdicts: off unless asked for
        self._backend = LlamaBackend(model=model, n_threads=n_threads, n_ctx=n_ctx, seed=seed,
                                     adapter=adapter)
        self.model_id = self._backend.model_id
        self.n_ctx = n_ctx
        self._grammar = read_yes_no_grammar()

    def judge(self, episode: Episode, messages: list[dict[str, str]]) -> Verdict:
        t0 = time.perf_counter()
        try:
            text = self._backend.generate(messages, self._grammar, 4).strip()
        except ValueError as e:
            # llama.cpp says "Requested tokens exceed context window"; name the fix instead
            raise BackendError(f"llama judge: {str(e).splitlines()[0]}; the episode text is too "
                               f"long for n_ctx={self.n_ctx}, pass a larger --n-ctx") from None
        g = parse_yes_no(text)
        return Verdict(yes=g == 1, raw=text, valid=g is not None,
                       latency_s=time.perf_counter() - t0, judge=f"llama-{self.model_id}")

    def close(self) -> None:
        self._backend.llm.close()


class OpenAIJudge:
    """Any OpenAI-compatible chat server; free-text answers read by parser g."""

    name = "openai"

    def __init__(self, model: str | None = None, base_url: str | None = None,
                 timeout_s: float = 60.0, on_error: str = "fallback",
                 fallback: RulesJudge | None = None, client: Any = None,
                 max_tokens: int = 64) -> None:
        if on_error not in ("fallback", "zero", "fail"):
            raise BackendError(f"unknown on_error {on_error!r}; choose one of fallback, zero, fail")
        if client is None:
            try:
                import openai
            except ImportError:
                raise BackendError("the openai judge needs the openai package: "
                                   "pip install 'offline-llmrl[openai]'") from None
            # a local server needs no key, but the client refuses to start without one
            key = None if os.environ.get("OPENAI_API_KEY") else "not-needed"
            client = openai.OpenAI(base_url=base_url, api_key=key, timeout=timeout_s)
        self.client = client
        self.model_id = str(model or "gpt-4o-mini")
        self.on_error = on_error
        self.fallback = fallback
        self.max_tokens = max_tokens

    def judge(self, episode: Episode, messages: list[dict[str, str]]) -> Verdict:
        t0 = time.perf_counter()
        try:
            res = self.client.chat.completions.create(model=self.model_id, messages=messages,
                                                      temperature=0, max_tokens=self.max_tokens)
            text = (res.choices[0].message.content or "").strip()
        except Exception as e:  # the client's error classes differ by version; all mean no answer
            if self.on_error == "fail":
                raise BackendError(f"openai judge: {type(e).__name__}: {e}") from None
            if self.on_error == "fallback" and self.fallback is not None:
                v = self.fallback.judge(episode, messages)
                return Verdict(yes=v.yes, raw=f"openai error ({type(e).__name__}); {v.raw}",
                               valid=False, latency_s=time.perf_counter() - t0, judge=v.judge)
            return Verdict(yes=False, raw=f"openai error ({type(e).__name__})", valid=False,
                           latency_s=time.perf_counter() - t0, judge=f"openai-{self.model_id}")
        g = parse_yes_no(text)
        return Verdict(yes=g == 1, raw=text, valid=g is not None,
                       latency_s=time.perf_counter() - t0, judge=f"openai-{self.model_id}")


def make_judge(kind: str, objective: Objective, options: dict[str, Any] | None = None) -> Judge:
    """``rules`` | ``llama`` | ``openai``, with the backend options of the run."""
    opts = dict(options or {})
    rules = RulesJudge(objective.rule, objective.name) if objective.rule is not None else None
    if kind == "rules":
        if rules is None:
            raise ProxyError(f"objective {objective.name!r} has no rule.yml; the rules judge "
                             "needs one (see prompts/proxy/conservative/rule.yml)")
        return rules
    if kind == "llama":
        return LlamaJudge(model=opts.get("model"), n_threads=int(opts.get("n_threads") or 2),
                          n_ctx=int(opts.get("n_ctx") or 2048), seed=int(opts.get("seed", 0)),
                          adapter=opts.get("adapter") or "none")
    if kind == "openai":
        return OpenAIJudge(model=opts.get("model"), base_url=opts.get("base_url"),
                           timeout_s=float(opts.get("timeout_s", 60.0)),
                           on_error=opts.get("on_error", "fallback"), fallback=rules)
    raise BackendError(f"--reward proxy judges with {', '.join(JUDGES)}; got backend {kind!r}")




def proxy_weights(weights: dict[str, float] | None) -> tuple[float, float]:
    """(w_env, w_proxy) from ``{"env": ..., "proxy": ...}``; proxy reward only by default."""
    w = dict(weights or {})
    unknown = sorted(set(w) - {"env", "proxy"})
    if unknown:
        raise ProxyError(f"unknown proxy weight {unknown[0]!r}; use env and proxy")
    return float(w.get("env", 0.0)), float(w.get("proxy", 1.0))


class ProxyRewardWrapper(gym.Wrapper):
    """Records each step's facts; at the last step a judge's Yes/No becomes the reward.

    Step reward: ``w_env * env_reward``, plus ``w_proxy * verdict`` on the episode's last step.
    """

    def __init__(self, env: gym.Env, judge: Judge, objective: Objective,
                 w_env: float = 0.0, w_proxy: float = 1.0) -> None:
        super().__init__(env)
        self.judge = judge
        self.objective = objective
        self.w_env, self.w_proxy = w_env, w_proxy
        self.dt = 1.0 / float(env.unwrapped.config.get("policy_frequency", 1))
        self._scene: Scene | None = None
        self.episode: Episode | None = None
        self.stats = EpisodeStats()
        self.last_verdict: Verdict | None = None
        self.last_text = ""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._scene = Scene.from_env(self.env)
        self.episode = Episode(dt=self.dt, lanes_count=len(self._scene.lanes),
                               start_lane=self._scene.ego.lane, start_speed=self._scene.ego.speed)
        self.stats = EpisodeStats()
        return obs, info

    def step(self, action):
        if self._scene is None or self.episode is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = ACTION_NAMES[int(action)]
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        after = Scene.from_env(self.env)
        ep = self.episode
        fact = StepFact.from_scenes(len(ep.facts), self.dt, a, self._scene, after, float(env_reward))
        ep.facts.append(fact)
        self._scene = after
        reward = self.w_env * float(env_reward)
        done = terminated or truncated
        verdict = None
        if done:
            ep.terminated, ep.truncated = bool(terminated), bool(truncated)
            verdict, text = self.verdict(ep)
            reward += self.w_proxy * verdict.reward
            info["proxy"] = {"verdict": verdict.answer, "reward": verdict.reward,
                             "valid": verdict.valid, "raw": verdict.raw, "judge": verdict.judge,
                             "latency_s": round(verdict.latency_s, 6), "text": text}
        st = self.stats
        st.env_return += float(env_reward)
        st.shaped_return += reward
        st.length += 1
        st.speed_sum += fact.speed
        st.collision |= fact.crashed
        # counted as in LLMRewardWrapper (actions), so the CSV column means the same in every run
        st.lane_changes += a in ("LANE_LEFT", "LANE_RIGHT")
        st.actions.append(a)
        info["env_reward"] = float(env_reward)
        info["shaped_reward"] = reward
        if verdict is not None:
            st.invalid = int(not verdict.valid)  # agreement stays nan: no per-step decisions
            info["episode_stats"] = {**st.summary(), "proxy_verdict": verdict.reward}
            self._scene = None
        return obs, reward, terminated, truncated, info

    def verdict(self, ep: Episode) -> tuple[Verdict, str]:
        text = describe_episode(ep)
        v = self.judge.judge(ep, self.objective.messages(text))
        self.last_verdict, self.last_text = v, text
        return v, text

    def close(self):
        closer = getattr(self.judge, "close", None)
        if closer is not None:
            closer()
        super().close()


def make_proxy_env(cfg: Any, backend: Any = None) -> gym.Env:
    """The ``--reward proxy`` training env; the judge comes from ``cfg.backend``.

    ``backend`` (the per-step decision backend) is not used: the proxy reward asks once per
    episode, not once per step.
    """
    objective = Objective.load(cfg.objective)
    w_env, w_proxy = proxy_weights(cfg.proxy_weights)
    judge = make_judge(cfg.backend, objective, cfg.backend_options)
    env = Monitor(make_raw_env(cfg.env_id, cfg.env_config))
    return ProxyRewardWrapper(env, judge, objective, w_env, w_proxy)




def rollout_verdicts(policy: Callable[[Any], int], env: ProxyRewardWrapper, episodes: int,
                     seed: int = 100) -> list[dict[str, Any]]:
    """Run ``policy(obs) -> action`` for seeded episodes; one verdict (with rho3) each."""
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, info = False, {}
        while not done:
            obs, _, term, trunc, info = env.step(policy(obs))
            done = term or trunc
        st, pv = info["episode_stats"], info["proxy"]
        out.append({"episode": i + 1, "seed": seed + i, "verdict": pv["verdict"],
                    "reward": pv["reward"], "valid": pv["valid"], "judge": pv["judge"],
                    "raw": pv["raw"], "env_return": round(st["env_return"], 4),
                    "length": st["length"], "collision": st["collision"], "text": pv["text"]})
    return out


def judge_run(run_dir: str | Path, episodes: int = 5, seed: int = 100, backend: str | None = None,
              objective: str | None = None,
              backend_options: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """The judge's verdict on episodes of a trained run's model, each with its rho3 text.

    The judge is the run's backend (``rules`` when it had none that judges) and objective,
    unless given.
    """
    from offline_llmrl.train import ALGOS, load_run

    cfg, model_file = load_run(Path(run_dir))
    kind = backend or (cfg.backend if cfg.backend in JUDGES else "rules")
    obj = Objective.load(objective or cfg.objective)
    opts = {**cfg.backend_options, **(backend_options or {})} if kind == cfg.backend else dict(
        backend_options or {})
    judge = make_judge(kind, obj, opts)
    model = ALGOS[cfg.algo].load(model_file, device="cpu")
    env = ProxyRewardWrapper(make_raw_env(cfg.env_id, cfg.env_config), judge, obj)
    try:
        return rollout_verdicts(lambda o: int(model.predict(o, deterministic=True)[0]), env,
                                episodes, seed)
    finally:
        env.close()


def yes_rate(verdicts: list[dict[str, Any]]) -> float:
    return sum(v["reward"] for v in verdicts) / len(verdicts) if verdicts else math.nan
