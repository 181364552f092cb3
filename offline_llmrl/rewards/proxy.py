"""The episode-level proxy reward (Kwon et al., "Reward Design with Language Models").

A judge reads rho = rho1 + rho2 + rho3 + rho4: the task, the user's objective with labelled
examples, the episode as text (parser f, ``describe_episode``) and the question, and answers
Yes or No (parser g, ``parse_yes_no``). The verdict is the reward of the episode's last step.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor

from offline_llmrl.actions import ACTION_NAMES
from offline_llmrl.env import make_raw_env
from offline_llmrl.rewards.episode import Episode, EpisodeStats, StepFact
from offline_llmrl.rewards.judges import Judge, Verdict
from offline_llmrl.rewards.objectives import Objective, ProxyError
from offline_llmrl.scene import Scene, is_lane_change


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
        before = self._scene
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        after = Scene.from_env(self.env)
        ep = self.episode
        fact = StepFact.from_scenes(len(ep.facts), self.dt, a, before, after, float(env_reward))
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
        st.add(a, is_lane_change(a, before), float(env_reward), reward, fact.speed, fact.crashed)
        info["env_reward"] = float(env_reward)
        info["shaped_reward"] = reward
        if verdict is not None:
            st.invalid = int(not verdict.valid)  # agreement stays nan: no per-step decisions
            info["episode_stats"] = {**st.summary(), "proxy_verdict": verdict.reward}
            self._scene = None
        return obs, reward, terminated, truncated, info

    def verdict(self, ep: Episode) -> tuple[Verdict, str]:
        text = self.objective.episode_text(ep)
        v = self.judge.judge(ep, self.objective.messages(text))
        self.last_verdict, self.last_text = v, text
        return v, text

    def close(self):
        closer = getattr(self.judge, "close", None)
        if closer is not None:
            closer()
        super().close()


def make_proxy_env(env_id: str, env_config: dict[str, Any] | None, judge: Judge,
                   objective: Objective, weights: dict[str, float] | None = None,
                   monitor: bool = True) -> ProxyRewardWrapper:
    """The ``--reward proxy`` training env: highway-env, a ``Monitor``, then the verdict."""
    w_env, w_proxy = proxy_weights(weights)
    env = make_raw_env(env_id, env_config)
    if monitor:
        env = Monitor(env)
    return ProxyRewardWrapper(env, judge, objective, w_env, w_proxy)
