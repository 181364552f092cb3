"""The per-step shaping wrapper: scene -> prompt -> backend -> reward, each step.

``make_shaped_env`` builds the training env: highway-env, a ``Monitor`` of the raw reward, then
``LLMRewardWrapper``.
"""

from __future__ import annotations

import time
from collections import Counter
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor

from offline_llmrl.actions import env_actions
from offline_llmrl.decision import Decision
from offline_llmrl.env import make_raw_env
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.rewards import RewardError, reward_spec
from offline_llmrl.rewards.amortized import AmortizedLabeller, Label
from offline_llmrl.rewards.episode import EpisodeStats
from offline_llmrl.rewards.step import WEIGHTED, CombinedWeights, default_weights, step_reward
from offline_llmrl.scene import Scene, is_lane_change


@dataclass
class _OpenStep:
    """A step paid the student's guess whose LLM answer is still out."""

    t: int  # the step's id (the wrapper's ``t`` after the step)
    action: str
    env_reward: float
    speed: float
    crashed: bool
    paid: float  # the reward stored for it
    guess: str | None  # the answer that was paid
    source: str  # who paid it: the student, a stand-in, or nothing yet (``none``)
    stats: EpisodeStats  # its episode's row, written once every answer of it is in


class LLMRewardWrapper(gym.Wrapper):
    """Replaces the env reward by an LLM-shaped one; the raw reward stays in ``info``.

    The decision for state s_t depends on s_t and the previous action only, so with
    ``overlap`` it is requested as soon as s_t is known (after reset or the previous step) and
    runs in a worker thread while the agent picks a_t, learns and the env steps; it reads only
    the frozen request. ``pool``: a worker pool shared by the envs of a vectorized run, so the
    requests of all envs are in flight together (one worker for an in-process model, which
    serves them as a queue; one per env for a server).
    """

    def __init__(self, env: gym.Env, backend: Any, reward: str = "combined",
                 prompt: PromptTemplate | None = None,
                 weights: CombinedWeights = CombinedWeights(), overlap: bool = True,
                 labeller: AmortizedLabeller | None = None,
                 pool: ThreadPoolExecutor | None = None) -> None:
        super().__init__(env)
        self.action_names = env_actions(env)  # the env's own indices
        spec = reward_spec(reward)
        if spec.per != "step":
            raise RewardError(f"reward {reward!r} is paid per episode; build it with make_proxy_env")
        if spec.needs_llm and backend is None:
            raise RewardError(f"reward {reward!r} needs an LLM backend; pass --backend rules|llama")
        self.backend = backend if spec.needs_llm else None
        self.reward = reward
        self.prompt = prompt or PromptTemplate.load()
        self.weights = weights
        self.mode = spec.mode
        # a worker thread pays only for backends that release the GIL while they wait (a model
        # or a server); for the rules backend the thread hand-off costs more than it hides
        pays = getattr(self.backend, "overlaps", False)
        threaded = overlap and pays and labeller is None and self.backend is not None
        self._own_pool = pool is None and threaded
        self._pool = (pool or ThreadPoolExecutor(1)) if threaded else None
        self._prefetched: Future | None = None
        self.labeller = labeller if self.backend is not None else None
        # steps taken by this env since it was made: after a step, that step's id (what
        # ``take_corrections`` names); kept out of ``info``, which stays deterministic
        self.t = 0
        self.last_latency_s: float | None = None  # the last step's decision, in seconds
        self._open: dict[int, _OpenStep] = {}  # ticket -> the step it answers
        self.corrections: list[tuple[int, float]] = []  # (step id, what to add to its reward)
        # steps after which a stored transition is gone (DQN's replay buffer per env column);
        # an answer later than that is counted as expired and changes nothing
        self.horizon: int | None = None
        self.expired = 0
        self._late_rows: list[dict[str, Any]] = []  # episodes whose last answer came late
        self._scene: Scene | None = None
        self._last_action: str | None = None
        self.stats = EpisodeStats()
        self.timing = {"env_s": 0.0, "llm_wait_s": 0.0, "scene_s": 0.0, "steps": 0}
        # who paid each step of this env's LLM term (episode.SOURCES), late corrections moved
        self.paid: Counter[str] = Counter()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._scene = Scene.from_env(self.env)
        self._last_action = None
        self.stats = EpisodeStats()
        self._prefetch()
        return obs, info

    def _prefetch(self) -> None:
        """With a worker pool, ask for the decision on the scene just reached right away."""
        if self._prefetched is not None:
            self._prefetched.cancel()
        self._prefetched = None
        if self._pool is not None and self._scene is not None:
            request = self.prompt.render(self._scene, self._last_action, self.mode)
            self._prefetched = self._pool.submit(self.backend.decide, request)

    def _ask(self) -> Decision | Future | Label | None:
        if self.backend is None or self._scene is None:
            return None
        if self._pool is not None:  # asked when the scene was reached (``_prefetch``)
            if self._prefetched is None:
                self._prefetch()
            pending, self._prefetched = self._prefetched, None
            return pending
        request = self.prompt.render(self._scene, self._last_action, self.mode)
        if self.labeller is not None:
            return self.labeller.label(request)
        return self.backend.decide(request)

    def _answer(self, pending: Decision | Future | Label | None
                ) -> tuple[Decision | None, str | None, int | None]:
        """This step's decision, its source and the ticket of its answer still out; late
        answers of earlier steps become corrections."""
        if isinstance(pending, Future):
            pending = pending.result()
        if isinstance(pending, Decision):
            return pending, "cache" if pending.cached else "llm", None
        if self.labeller is None:
            return None, None, None
        mine = set(self._open)
        if pending is not None and pending.ticket is not None:
            mine.add(pending.ticket)
            if pending.wait:  # a student not yet shown faithful: the model pays this step
                self.labeller.wait_for(pending.ticket)
        arrived = self.labeller.collect(tickets=mine)
        decision, source = (pending.decision, pending.source) if pending else (None, None)
        ticket = None
        if pending is not None and pending.ticket is not None:
            self.stats.llm_calls += 1
            if pending.ticket in arrived:
                self.labeller.in_time(pending.source)
                decision, source = arrived.pop(pending.ticket), "llm"
            else:
                ticket = pending.ticket
        self._correct(arrived)
        return decision, source, ticket

    def _correct(self, arrived: dict[int, Decision]) -> None:
        """Each late answer is paid as it would have been in time (an invalid one as its
        backend's ``on_error`` answered it); what it adds to the stored reward is a correction,
        and its episode's row shows what was finally paid."""
        for ticket, d in arrived.items():
            o = self._open.pop(ticket, None)
            if o is None:
                continue
            st = o.stats
            st.open -= 1
            if self.horizon is not None and self.t - o.t >= self.horizon:
                self.expired += 1  # its transition has left the buffer: the guess stays paid
            else:
                shaped, _ = step_reward(self.reward, o.action, d, o.env_reward, o.speed,
                                        o.crashed, self.weights)
                self.corrections.append((o.t, shaped - o.paid))
                st.shaped_return += shaped - o.paid
                if o.guess is None:  # a cold step paid no LLM term: now it has one
                    st.asked += 1
                    st.agree += o.action == d.best
                else:
                    st.agree += (o.action == d.best) - (o.action == o.guess)
                st.invalid += not d.valid
                st.sources[o.source] -= 1
                st.sources["llm"] += 1
                self.paid[o.source] -= 1
                self.paid["llm"] += 1
                if self.labeller is not None:
                    self.labeller.paid_late(o.source)
            if st.open == 0 and st.ended:
                self._late_rows.append(st.summary())

    def collect_late(self, block: bool = False) -> None:
        """Late answers that arrived between steps (all of them with ``block``) as corrections."""
        if self.labeller is not None:
            self._correct(self.labeller.collect(block=block, tickets=set(self._open)))

    def take_corrections(self) -> list[tuple[int, float]]:
        """What late LLM answers add to the stored rewards of earlier steps, once each. Added,
        not put in place: PPO's stored reward of a truncated step also holds gamma times the
        value of the state it stopped in."""
        out, self.corrections = self.corrections, []
        return out

    def take_rows(self) -> list[dict[str, Any]]:
        """The rows of episodes whose last late answer has come in, once each."""
        out, self._late_rows = self._late_rows, []
        return out

    def finish(self) -> list[dict[str, Any]]:
        """Waits for the answers still out; the rows of the episodes they complete."""
        self.collect_late(block=True)
        return self.take_rows()

    def step(self, action):
        if self._scene is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = self.action_names[int(action)]
        changes_lane = is_lane_change(a, self._scene)
        tm = self.timing
        t0 = time.perf_counter()
        pending = self._ask()
        t1 = time.perf_counter()
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        t2 = time.perf_counter()
        uenv = self.env.unwrapped
        speed = float(uenv.vehicle.speed)
        crashed = bool(uenv.vehicle.crashed)
        self.t += 1
        decision, source, ticket = self._answer(pending)
        t3 = time.perf_counter()
        tm["env_s"] += t2 - t1
        tm["llm_wait_s"] += (t3 - t2) + (t1 - t0)
        tm["steps"] += 1
        shaped, llm_reward = step_reward(self.reward, a, decision, float(env_reward), speed, crashed,
                                         self.weights)
        st = self.stats
        st.add(a, changes_lane, float(env_reward), shaped, speed, crashed)
        if ticket is not None:
            st.open += 1
            self._open[ticket] = _OpenStep(self.t, a, float(env_reward), speed, crashed, shaped,
                                           decision.best if decision else None, source, st)
        info["env_reward"] = float(env_reward)
        info["shaped_reward"] = shaped
        info["llm_source"] = source
        self.last_latency_s = decision.latency_s if decision is not None else None
        if self.backend is not None:
            source = source or "none"
            st.sources[source] += 1
            st.llm_calls += source == "llm" and self.labeller is None
            self.paid[source] += 1
            if self.labeller is not None:
                self.labeller.pay(source)
        if decision is not None:
            st.asked += 1
            st.agree += a == decision.best
            st.invalid += not decision.valid
            info.update(llm_best=decision.best, llm_second=decision.second,
                        llm_reward=llm_reward, llm_cached=decision.cached,
                        llm_valid=decision.valid)
        self._last_action = a
        done = terminated or truncated
        t4 = time.perf_counter()
        self._scene = None if done else Scene.from_env(self.env)
        tm["scene_s"] += time.perf_counter() - t4
        self._prefetch()
        if done:
            st.ended = True
            if st.open == 0:
                info["episode_stats"] = st.summary()
        rows = self.take_rows()
        if rows:
            info["late_episode_stats"] = rows
        return obs, shaped, terminated, truncated, info

    def close(self):
        # the request for the state the run stops in was sent when that state was reached;
        # wait for it rather than cancel it, so a backend's counts do not depend on whether
        # its worker had picked the request up yet (its answer still fills the cache)
        pending, self._prefetched = self._prefetched, None
        if pending is not None:
            try:
                pending.result()
            except Exception:  # noqa: BLE001 - the run is over; its step saw no such error
                pass
        if self._pool is not None and self._own_pool:
            self._pool.shutdown(wait=True)
        if self.labeller is not None:
            self.labeller.close()
        super().close()


def combined_weights(env: gym.Env, weights: dict[str, float] | None = None,
                     reward: str = "combined") -> CombinedWeights:
    """A per-step reward's weights: ``weights`` over the shipped defaults
    (``configs/rewards.yml``, the combined reward's where ``reward`` has none of its own); the
    speed range defaults to the env's reward_speed_range."""
    lo, hi = env.unwrapped.config.get("reward_speed_range", [20, 30])
    shipped = reward if reward in WEIGHTED else "combined"
    try:
        return CombinedWeights(**{"v_min": float(lo), "v_max": float(hi),
                                  **default_weights(weights, shipped)})
    except TypeError:
        known = ", ".join(CombinedWeights.__dataclass_fields__)
        raise RewardError(f"unknown combined-reward weight in {sorted(weights or {})}; "
                          f"use {known}") from None


def make_shaped_env(env_id: str, config: dict[str, Any] | None = None, backend: Any = None,
                    reward: str = "env", prompt: PromptTemplate | None = None,
                    weights: CombinedWeights | dict[str, float] | None = None,
                    overlap: bool = True, monitor: bool = True,
                    labeller: AmortizedLabeller | None = None,
                    pool: ThreadPoolExecutor | None = None,
                    raw: gym.Env | None = None) -> gym.Env:
    """The training env of a per-step reward: highway-env, a ``Monitor``, then the shaping.

    ``weights``: the combined reward's weights, or a dict of some of them (a, b, c, v_min, v_max).
    ``raw``: the env to wrap (e.g. one of an EnvPool batch) instead of highway-env's ``env_id``.
    """
    env = raw if raw is not None else make_raw_env(env_id, config)
    if monitor:
        env = Monitor(env)
    if not isinstance(weights, CombinedWeights):
        weights = combined_weights(env, weights, reward)
    return LLMRewardWrapper(env, backend, reward, prompt, weights, overlap, labeller, pool)
