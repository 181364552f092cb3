"""``make_env`` and the shaping wrapper: scene -> prompt -> backend -> reward, each step."""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway envs)
from stable_baselines3.common.monitor import Monitor

from offline_llmrl import rewards as R
from offline_llmrl.actions import ACTION_NAMES
from offline_llmrl.decision import Decision
from offline_llmrl.prompts import PromptTemplate
from offline_llmrl.scene import Scene

gym.register_envs(highway_env)


class EnvError(ValueError):
    pass


def env_ids() -> list[str]:
    return sorted(k for k in gym.registry if k.startswith(("highway", "merge", "roundabout")))


def make_raw_env(env_id: str, config: dict[str, Any] | None = None,
                 render_mode: str | None = None) -> gym.Env:
    if env_id not in gym.registry:
        raise EnvError(f"unknown env {env_id!r}; choose one of {', '.join(env_ids())}")
    return gym.make(env_id, config=dict(config or {}), render_mode=render_mode)


@dataclass
class EpisodeStats:
    env_return: float = 0.0
    shaped_return: float = 0.0
    length: int = 0
    agree: int = 0
    asked: int = 0
    invalid: int = 0
    lane_changes: int = 0
    speed_sum: float = 0.0
    collision: bool = False
    actions: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {
            "env_return": self.env_return,
            "shaped_return": self.shaped_return,
            "length": self.length,
            "llm_agreement": self.agree / self.asked if self.asked else float("nan"),
            "llm_invalid": self.invalid,
            "lane_changes": self.lane_changes,
            "mean_speed": self.speed_sum / max(self.length, 1),
            "collision": int(self.collision),
        }


class LLMRewardWrapper(gym.Wrapper):
    """Replaces the env reward by an LLM-shaped one; the raw reward stays in ``info``.

    The decision for state s_t is requested before ``env.step(a_t)``; with ``overlap`` the
    backend runs in a worker thread while the env steps (it reads only the frozen request).
    """

    def __init__(self, env: gym.Env, backend: Any, reward: str = "combined",
                 prompt: PromptTemplate | None = None,
                 weights: R.CombinedWeights = R.CombinedWeights(), overlap: bool = True) -> None:
        super().__init__(env)
        if reward not in R.REWARDS:
            raise EnvError(f"unknown reward {reward!r}; choose one of {', '.join(R.REWARDS)}")
        if R.needs_llm(reward) and backend is None:
            raise EnvError(f"reward {reward!r} needs an LLM backend; pass --backend rules|llama")
        self.backend = backend if reward != "env" else None
        self.reward = reward
        self.prompt = prompt or PromptTemplate.load("default")
        self.weights = weights
        self.mode = "two" if R.needs_two_answers(reward) else "one"
        # a worker thread pays only for backends that release the GIL while they wait (a model
        # or a server); for the rules backend the thread hand-off costs more than it hides
        pays = getattr(self.backend, "overlaps", False)
        self._pool = ThreadPoolExecutor(1) if (overlap and pays) else None
        self._scene: Scene | None = None
        self._last_action: str | None = None
        self.stats = EpisodeStats()
        self.timing = {"env_s": 0.0, "llm_wait_s": 0.0, "scene_s": 0.0, "steps": 0}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._scene = Scene.from_env(self.env)
        self._last_action = None
        self.stats = EpisodeStats()
        return obs, info

    def _ask(self) -> Decision | Future | None:
        if self.backend is None or self._scene is None:
            return None
        request = self.prompt.render(self._scene, self._last_action, self.mode)
        if self._pool is not None:
            return self._pool.submit(self.backend.decide, request)
        return self.backend.decide(request)

    def step(self, action):
        a = ACTION_NAMES[int(action)]
        # a lane change at the road's edge does nothing: count only available ones
        changes_lane = a in ("LANE_LEFT", "LANE_RIGHT") and (
            self._scene is None or a in self._scene.available_actions)
        tm = self.timing
        t0 = time.perf_counter()
        pending = self._ask()
        t1 = time.perf_counter()
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        t2 = time.perf_counter()
        decision = pending.result() if isinstance(pending, Future) else pending
        t3 = time.perf_counter()
        tm["env_s"] += t2 - t1
        tm["llm_wait_s"] += (t3 - t2) + (t1 - t0)
        tm["steps"] += 1
        uenv = self.env.unwrapped
        speed = float(uenv.vehicle.speed)
        crashed = bool(uenv.vehicle.crashed)
        shaped, llm_reward = self._shape(a, decision, float(env_reward), speed, crashed)
        st = self.stats
        st.env_return += float(env_reward)
        st.shaped_return += shaped
        st.length += 1
        st.speed_sum += speed
        st.collision |= crashed
        st.lane_changes += changes_lane
        st.actions.append(a)
        info["env_reward"] = float(env_reward)
        info["shaped_reward"] = shaped
        if decision is not None:
            st.asked += 1
            st.agree += a == decision.best
            st.invalid += not decision.valid
            info.update(llm_best=decision.best, llm_second=decision.second,
                        llm_reward=llm_reward, llm_cached=decision.cached,
                        llm_latency_s=decision.latency_s, llm_valid=decision.valid)
        self._last_action = a
        done = terminated or truncated
        t4 = time.perf_counter()
        self._scene = None if done else Scene.from_env(self.env)
        tm["scene_s"] += time.perf_counter() - t4
        if done:
            info["episode_stats"] = st.summary()
        return obs, shaped, terminated, truncated, info

    def _shape(self, action: str, d: Decision | None, env_reward: float, speed: float,
               crashed: bool) -> tuple[float, float | None]:
        if self.reward == "env" or d is None:
            return env_reward, None
        if self.reward == "next-best":
            llm = R.next_best(action, d)
            return llm, llm
        llm = R.absolute(action, d)
        if self.reward == "absolute":
            return llm, llm
        return R.combined(speed, crashed, llm, self.weights), llm

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        super().close()


def make_env(env_id: str, config: dict[str, Any] | None = None, backend: Any = None,
             reward: str = "env", prompt: PromptTemplate | None = None,
             weights: R.CombinedWeights | dict[str, float] | None = None, overlap: bool = True,
             monitor: bool = True) -> gym.Env:
    """The training env: highway-env, a ``Monitor`` of the raw reward, then the shaping.

    ``weights``: the combined reward's weights, or a dict of some of them (a, b, c, v_min, v_max).
    """
    env = make_raw_env(env_id, config)
    if monitor:
        env = Monitor(env)
    if not isinstance(weights, R.CombinedWeights):
        # the speed range defaults to the env's own reward_speed_range
        lo, hi = env.unwrapped.config.get("reward_speed_range", [20, 30])
        weights = R.CombinedWeights(**{"v_min": float(lo), "v_max": float(hi), **(weights or {})})
    return LLMRewardWrapper(env, backend, reward, prompt, weights, overlap)
