"""The episode-level proxy reward (Kwon et al., "Reward Design with Language Models").

A judge reads rho = rho1 + rho2 + rho3 + rho4: the task, the user's objective with labelled
examples, the episode as text (parser f, ``describe_episode``) and the question, and answers
Yes or No (parser g, ``parse_yes_no``).

Where the verdict is paid (``credit``):

- ``last`` (default): the reward of the episode's last step (the paper's framing); discounted
  by gamma, it reaches the first steps of a 30-step episode as gamma ** 29, so proxy runs
  train with gamma 0.97 (0.41 there; 0.8 ** 29 is 0.0015), from ``configs/<algo>.yml``.
- ``spread``: every transition of the episode is paid the verdict once it is known.

Either way the verdict may come after the episode: each step has an id (the wrapper's ``t``
after the step) and the wrapper hands the trainer what the verdict adds to each stored reward
(``take_corrections``), which ``training.DeferredLabels`` writes into DQN's replay buffer or PPO's
rollout before its advantages; so a model judge answers in a worker thread while the agent
drives on.
"""

from __future__ import annotations

from concurrent.futures import Executor, Future, ThreadPoolExecutor, wait
from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor

from offline_llmrl.actions import env_actions
from offline_llmrl.env import make_raw_env
from offline_llmrl.rewards.episode import Episode, EpisodeStats, StepFact
from offline_llmrl.rewards.judges import Judge, Verdict
from offline_llmrl.rewards.objectives import Objective, ProxyError
from offline_llmrl.rewards.settings import check_credit, proxy_weights
from offline_llmrl.scene import Scene, is_lane_change

MAX_PENDING = 2  # episodes that may wait for their verdict while the next one is driven


class ProxyRewardWrapper(gym.Wrapper):
    """Records each step's facts; when the episode ends a judge's Yes/No becomes reward.

    Step reward: ``w_env * env_reward``, plus ``w_proxy * verdict`` on the last step
    (``credit="last"``) or on every step of the episode (``credit="spread"``, written back).
    ``pool``: a worker that runs the judge, so the next episode starts before the verdict is
    in; its episode row (``info["late_episode_stats"]``) and what it adds to the stored rewards
    (``take_corrections``) follow. At most ``max_pending`` episodes wait for their verdict: when
    the judge is slower than the driving, an episode's end waits for the oldest verdict, so
    the rewards the agent learns from are never more than a few episodes old (unbounded, the
    bundled judge fell 2,400-2,800 steps behind mid-run on 2 shared cores).
    """

    def __init__(self, env: gym.Env, judge: Judge, objective: Objective,
                 w_env: float = 0.0, w_proxy: float = 1.0, credit: str = "last",
                 pool: Executor | None = None, max_pending: int = MAX_PENDING) -> None:
        super().__init__(env)
        self.action_names = env_actions(env)  # the env's own indices
        if max_pending < 1:
            raise ProxyError(f"max_pending must be at least 1, got {max_pending}")
        self.max_pending = max_pending
        self.judge = judge
        self.objective = objective
        self.w_env, self.w_proxy = w_env, w_proxy
        self.credit = check_credit(credit)
        self.pool = pool
        self.dt = 1.0 / float(env.unwrapped.config.get("policy_frequency", 1))
        self._scene: Scene | None = None
        self.episode: Episode | None = None
        self.stats = EpisodeStats()
        self.last_verdict: Verdict | None = None
        self.last_text = ""
        self.t = 0  # step id over the wrapper's life: after a step, that step's (not in ``info``)
        self._ids: list[int] = []  # the running episode's step ids
        self.corrections: list[tuple[int, float]] = []
        self._pending: list[tuple[Future, Episode, list[int], EpisodeStats]] = []
        self.late_stats: list[dict[str, Any]] = []  # rows of episodes judged after they ended
        self.owns_pool = False  # close() shuts the pool down

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._scene = Scene.from_env(self.env)
        self.episode = Episode(dt=self.dt, lanes_count=len(self._scene.lanes),
                               start_lane=self._scene.ego.lane, start_speed=self._scene.ego.speed)
        self.stats = EpisodeStats()
        self._ids = []
        return obs, info

    def step(self, action):
        if self._scene is None or self.episode is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        self.collect_late()
        a = self.action_names[int(action)]
        before = self._scene
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        after = Scene.from_env(self.env)
        ep = self.episode
        fact = StepFact.from_scenes(len(ep.facts), self.dt, a, before, after, float(env_reward))
        ep.facts.append(fact)
        self._scene = after
        self.t += 1
        self._ids.append(self.t)
        reward = self.w_env * float(env_reward)
        done = terminated or truncated
        st = self.stats
        verdict: Verdict | None = None
        if done:
            ep.terminated, ep.truncated = bool(terminated), bool(truncated)
            if self.pool is not None:
                future = self.pool.submit(self.verdict, ep)
                if self._pending:
                    if len(self._pending) >= self.max_pending:  # bounded lag: wait for the oldest
                        wait([self._pending[0][0]])
                    self.collect_late()
                if future.done():  # answered already (a cache hit): paid with its own step,
                    verdict, text = future.result()  # which SB3 has not stored yet
                else:
                    self._pending.append((future, ep, self._ids, st))
            else:
                verdict, text = self.verdict(ep)
            if verdict is not None:
                reward += self.w_proxy * verdict.reward
                self._credit(self._ids, verdict, returned=True)
                info["proxy"] = self._info(verdict, text)
        st.add(a, is_lane_change(a, before), float(env_reward), reward, fact.speed, fact.crashed)
        if verdict is not None and self.credit == "spread":  # the earlier steps, as added to
            st.shaped_return += self.w_proxy * verdict.reward * (len(self._ids) - 1)
        info["env_reward"] = float(env_reward)
        info["shaped_reward"] = reward
        if done:
            if verdict is not None:
                info["episode_stats"] = self._row(st, verdict)
            self._scene = None
        if self.late_stats:
            info["late_episode_stats"], self.late_stats = self.late_stats, []
        return obs, reward, terminated, truncated, info

    def _info(self, verdict: Verdict, text: str) -> dict[str, Any]:
        return {"verdict": verdict.answer, "reward": verdict.reward, "valid": verdict.valid,
                "raw": verdict.raw, "judge": verdict.judge,
                "latency_s": round(verdict.latency_s, 6), "text": text,
                "reasons": list(verdict.reasons) if verdict.judge.startswith("rules") else None}

    def _row(self, st: EpisodeStats, verdict: Verdict | None) -> dict[str, Any]:
        assert verdict is not None
        st.invalid = int(not verdict.valid)  # agreement stays nan: no per-step decisions
        return {**st.summary(), "proxy_verdict": verdict.reward}

    def _credit(self, ids: list[int], verdict: Verdict, returned: bool) -> None:
        """What the verdict adds to the stored rewards: every step's (``spread``) or the last
        step's (``last``), except the last step's when it was returned with it (``returned``)."""
        bonus = self.w_proxy * verdict.reward
        if bonus == 0.0:
            return
        paid = ids if self.credit == "spread" else ids[-1:]
        self.corrections += [(i, bonus) for i in paid if not (returned and i == ids[-1])]

    def collect_late(self, block: bool = False) -> None:
        """Verdicts the worker has given (all of them with ``block``): their corrections and
        their episodes' rows."""
        keep = []
        for future, ep, ids, st in self._pending:
            if not (block or future.done()):
                keep.append((future, ep, ids, st))
                continue
            verdict, _text = future.result()
            self._credit(ids, verdict, returned=False)
            bonus = self.w_proxy * verdict.reward
            st.shaped_return += bonus * (len(ids) if self.credit == "spread" else 1)
            self.late_stats.append(self._row(st, verdict))
        self._pending = keep

    additive_corrections = True  # a correction is added to the stored reward, not put in its place

    def take_corrections(self) -> list[tuple[int, float]]:
        """What a verdict adds to the rewards of earlier steps, once each. Added, not put in
        place: PPO's stored reward of a truncated last step also holds gamma times the value
        of the state it stopped in."""
        out, self.corrections = self.corrections, []
        return out

    def finish(self) -> list[dict[str, Any]]:
        """Waits for the verdicts still out; the rows of their episodes."""
        self.collect_late(block=True)
        out, self.late_stats = self.late_stats, []
        return out

    def verdict(self, ep: Episode) -> tuple[Verdict, str]:
        text = self.objective.episode_text(ep)
        v = self.judge.judge(ep, self.objective.messages(text))
        self.last_verdict, self.last_text = v, text
        return v, text

    def close(self):
        for future, *_ in self._pending:
            future.cancel()
        if self.owns_pool and self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
        closer = getattr(self.judge, "close", None)
        if closer is not None:
            closer()
        super().close()


def make_proxy_env(env_id: str, env_config: dict[str, Any] | None, judge: Judge,
                   objective: Objective, weights: dict[str, float] | None = None,
                   monitor: bool = True, credit: str = "last",
                   judge_worker: bool = False, max_pending: int = MAX_PENDING,
                   raw: gym.Env | None = None) -> ProxyRewardWrapper:
    """The ``--reward proxy`` training env: highway-env, a ``Monitor``, then the verdict.

    ``judge_worker``: the judge answers in a worker thread of its own. ``raw``: the env to
    wrap (e.g. one of an EnvPool batch) instead of highway-env's ``env_id``.
    """
    w_env, w_proxy = proxy_weights(weights)
    env = raw if raw is not None else make_raw_env(env_id, env_config)
    if monitor:
        env = Monitor(env)
    pool = ThreadPoolExecutor(1, thread_name_prefix="judge") if judge_worker else None
    wrapper = ProxyRewardWrapper(env, judge, objective, w_env, w_proxy, credit, pool, max_pending)
    wrapper.owns_pool = pool is not None
    return wrapper
