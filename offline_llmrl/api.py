"""The Python API for your own training loop: ``make_env``, ``make_backend`` and ``evaluate``.

``make_env`` builds the env that ``offline-llmrl train`` trains on, from the same builders
(``offline_llmrl.build``) and the same defaults (``offline_llmrl.config.TrainConfig``): the
simulator's env (EnvPool's C++ port by default where it ports the env, else highway-env), a
``Monitor`` of the raw reward, then the LLM-shaped reward, with the reward student for a model
backend under a budget below 1; several envs stepped together with ``settings={"n_envs": N}``.
The raw env reward of each step stays in ``info["env_reward"]``. ``evaluate`` plays the
held-out evaluation episodes of every run and grid (50 episodes from seed 10000) with any
policy, on an env id or on an env of your own.

    import offline_llmrl
    from stable_baselines3 import DQN

    env = offline_llmrl.make_env("highway-fast-v0", backend="rules", reward="combined")
    model = DQN("MlpPolicy", env).learn(2000)
    print(offline_llmrl.evaluate(model, "highway-fast-v0")["mean_env_reward"])

Everything here is re-exported by the package: ``offline_llmrl.make_env`` is this module's
``make_env``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnv

from offline_llmrl.backends import Backend
from offline_llmrl.build import build_backend, build_env, build_labeller
from offline_llmrl.config import STUDENT_FILE, TrainConfig, default_prompt
from offline_llmrl.env import make_raw_env
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.evaluation import (
    EVAL_EPISODES,
    EVAL_SEED,
    check_protocol_env,
    evaluate_policy,
    evaluate_run,
)
from offline_llmrl.scene import STYLE_HEADWAYS

__all__ = ["evaluate", "make_backend", "make_config", "make_env"]

DEFAULT_ENV = TrainConfig.env_id  # highway-fast-v0


def make_config(env_id: str = DEFAULT_ENV, backend: str = "rules", reward: str = "combined",
           prompt: str | None = None, llm_budget: float | None = None, *, seed: int = 0,
           sim: str | None = None,
           env_config: dict[str, Any] | None = None, weights: dict[str, float] | None = None,
           objective: str | Path | None = None, settings: dict[str, Any] | None = None,
           **options: Any) -> TrainConfig:
    """The ``TrainConfig`` that ``make_env`` and ``make_backend`` build from, checked.

    The arguments are those of ``make_env``. ``offline_llmrl.train(cfg, out)`` trains
    the SB3 run of this config into the run folder ``out``, as ``offline-llmrl train`` does.
    """
    llm: dict[str, Any] = {"backend": backend, "options": dict(options),
                           "prompt": default_prompt(prompt, backend, options.get("model"),
                                                    options.get("adapter"))}
    if llm_budget is not None:
        llm["budget"] = llm_budget
    rew: dict[str, Any] = {"name": reward}
    if weights:
        rew["weights"] = dict(weights)
    if objective is not None:
        rew["objective"] = str(objective)
    data: dict[str, Any] = {"env_id": env_id, "seed": seed, "env_config": dict(env_config or {}),
                            "reward": rew, "llm": llm}
    if sim is not None:
        data["sim"] = sim
    for key, value in (settings or {}).items():
        if key in ("reward", "llm") and isinstance(value, dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    cfg = TrainConfig.from_dict(data, where="make_env")
    cfg.validate()
    return cfg


def make_env(env_id: str = DEFAULT_ENV, backend: str = "rules", reward: str = "combined",
             prompt: str | None = None, llm_budget: float | None = None, *, seed: int = 0,
             sim: str | None = None,
             env_config: dict[str, Any] | None = None, weights: dict[str, float] | None = None,
             objective: str | Path | None = None, settings: dict[str, Any] | None = None,
             **options: Any) -> gym.Env | VecEnv:
    """The training env of ``offline-llmrl train``, for a loop of your own.

    Args:
        env_id: a highway-env id whose actions are highway's five meta-actions.
        backend: who decides each step (``rules``, ``lookahead``, ``llama``, ``openai``,
            ``transformers``; ``none`` with ``reward="env"``), or judges the episode
            (``reward="proxy"``).
        reward: ``combined``, ``absolute``, ``next-best``, ``env-llm``, ``env`` (paid per step) or
            ``proxy``
            (an episode verdict).
        prompt: a prompt variant's name or folder; ``None`` gives ``train``'s default
            (``adapter-lookahead-conservative`` for the bundled llama model with its adapter, else
            ``paper``, the paper's prompt, once named ``default``).
        llm_budget: the share of steps that may ask the model; ``None`` gives ``train``'s
            default (0.05 for a model backend, with the reward student answering the rest;
            every step for the rules backends); ``1.0`` asks it on every step.
        seed: the run's seed (the reward student's and the audit's random streams; EnvPool's
            env is made with it).
        sim: what simulates: ``"highway-env"`` or ``"envpool"`` (EnvPool's C++ port, the
            scene read from its observation); ``None`` gives ``train``'s default: EnvPool for
            ``highway-fast-v0`` and ``highway-v0`` where it is installed, else highway-env.
        env_config: highway-env config overrides, such as ``{"lanes_count": 4}``.
        weights: the combined reward's weights (``a``, ``b``, ``c``, ``v_min``, ``v_max``);
            those left out come from ``configs/rewards.yml`` (c = 3) and the env.
        objective: the proxy reward's objective (a ``prompts/proxy/`` name or a folder).
        settings: any other ``TrainConfig`` setting in its nested layout, such as
            ``{"llm": {"cache": False}, "reward": {"credit": "spread"}}``, or
            ``{"n_envs": 2}`` for several envs stepped together.
        **options: the backend's options (``model``, ``adapter``, ``n_threads``,
            ``base_url``, ...); one the backend does not take is an error naming those it does.

    Returns:
        One env (``n_envs`` 1, the default): a ``gymnasium.Env``, the shaping wrapper
        (``LLMRewardWrapper``, or ``ProxyRewardWrapper`` for ``reward="proxy"``) over a
        ``Monitor`` of the simulator's env: ``LLMRewardWrapper<Monitor<EnvPoolEnv>>`` on
        EnvPool (``sim="envpool"``, the default for ``highway-fast-v0`` and ``highway-v0``
        where EnvPool is installed), ``LLMRewardWrapper<Monitor<highway-env's env>>`` on
        ``sim="highway-env"``. Several (``settings={"n_envs": N}``): SB3's vectorized env of N
        such envs, one each, sharing the backend: a ``BatchedVecEnv`` (one EnvPool batch
        stepped in one call) on EnvPool, a ``DummyVecEnv`` on highway-env (either under a
        ``VecEnvWrapper`` that closes their shared LLM worker pool where they have one).
        Each step's ``info`` holds ``env_reward``, ``shaped_reward`` and the decision (the same
        ``info`` for the same seed and actions: timings stay on the wrapper, its ``timing``
        and ``last_latency_s``); each episode's last ``info`` holds ``episode_stats``. An
        answer that arrives after its step (the reward student's LLM calls, a judge's
        verdict) is handed out by the shaping wrapper's ``take_corrections()`` as
        ``(step_id, delta)``, where ``step_id`` is the wrapper's ``t`` after that step: add
        ``delta`` to that step's stored reward (``offline_llmrl.DeferredLabels()`` does it for
        an SB3 model, one env or several). Close the env to stop its worker threads.

    Raises:
        OfflineLLMRLError: a name that does not resolve, a value out of range, a backend
            option the backend does not take; one line that names the fix.
    """
    cfg = make_config(env_id, backend, reward, prompt, llm_budget, seed=seed, sim=sim,
                      env_config=env_config, weights=weights, objective=objective,
                      settings=settings, **options)
    # the composition of training.train: backend, then reward student, then env
    per_step = cfg.reward.spec.per != "episode"
    backend_ = build_backend(cfg) if per_step else None
    folder = cfg.llm.student_folder
    given = folder / STUDENT_FILE if folder is not None else None
    labeller = build_labeller(cfg, backend_, given)
    return build_env(cfg, backend_, labeller)


def make_backend(name: str = "rules", prompt: str | None = None, *, cache: bool = True,
                 **options: Any) -> Backend | None:
    """A decision backend as ``train`` builds it: the prompt's driving style, and the SQLite
    decision cache over a model backend (``cache=False``: none).

    ``backend.decide(request)`` answers a ``DecisionRequest``
    (``PromptTemplate.load(prompt).render(scene, last_action)``) with a ``Decision``;
    ``backend.complete(messages, grammar, max_tokens)`` answers a chat. ``name="none"`` gives
    ``None``. ``options`` are the backend's own (``model``, ``adapter``, ``base_url``, ...).
    """
    cfg = make_config(backend=name, reward="env" if name == "none" else "combined", prompt=prompt,
                 settings={"llm": {"cache": cache}}, **options)
    return build_backend(cfg)


def evaluate(agent: Any, env: str | gym.Env | Callable[[], gym.Env] = DEFAULT_ENV, *,
             episodes: int = EVAL_EPISODES, seed: int = EVAL_SEED,
             env_config: dict[str, Any] | None = None, style: str = "default",
             env_id: str | None = None) -> dict[str, Any]:
    """The evaluation protocol of every run and grid: ``episodes`` episodes of the unshaped env,
    episode ``i`` reset with seed ``seed + i`` (50 from the held-out seed 10000 by default),
    every episode kept.

    Args:
        agent: a run folder made by ``train`` (its own env and config are used, and training
            seeds in the evaluation range are refused), a model with SB3's
            ``predict(obs, deterministic=True)``, or a callable ``obs -> action``.
        env: what to play (not for a run folder): a highway-env id (made unshaped, on
            highway-env), or a gymnasium env of your own over a highway-env env (or EnvPool's
            port), such as one under your own observation wrappers, or a function that makes
            one. The agent sees the observations the env returns; the return is the reward it
            returns. An env you pass stays open (close it yourself); one your function makes is
            closed. An env that pays the LLM-shaped reward (``make_env``'s) is refused.
        episodes: evaluation episodes.
        seed: the seed of the first episode.
        env_config: highway-env config overrides (with an env id only).
        style: the prompt style whose rules driver ``rules_agreement`` compares with
            (``default``, ``conservative``, ``aggressive``; not for a run folder).
        env_id: the former name of ``env``, for an env id.

    Returns:
        The figures of ``eval.json``: ``mean_env_reward``, ``collision_rate``, ``mean_speed``,
        ``lane_changes_per_episode``, ``mean_time_headway``, ``rules_agreement``, ... and
        ``per_episode``, one record per episode.

    Raises:
        OfflineLLMRLError: an unknown style, an env that is not a highway-env env or pays the
            shaped reward, ``env_config`` beside an env of your own.
    """
    if style not in STYLE_HEADWAYS:
        raise OfflineLLMRLError(f"evaluate: unknown style {style!r}; choose one of "
                                f"{', '.join(STYLE_HEADWAYS)}")
    if env_id is not None:
        if not (isinstance(env, str) and env in (DEFAULT_ENV, env_id)):
            raise OfflineLLMRLError("evaluate: give env or env_id, not both")
        env = env_id
    if isinstance(agent, (str, Path)):
        return evaluate_run(Path(agent), episodes, seed, env_config)
    if hasattr(agent, "predict"):
        model = agent

        def policy(obs: Any) -> int:
            return int(model.predict(obs, deterministic=True)[0])
    elif callable(agent):
        def policy(obs: Any) -> int:
            return int(agent(obs))
    else:
        raise TypeError("evaluate: give a run folder, a model with predict(), or a callable "
                        f"obs -> action, not {type(agent).__name__}")
    if isinstance(env, str):
        played, owned = make_raw_env(env, env_config), True
    else:
        if env_config:
            raise OfflineLLMRLError("evaluate: env_config sets up an env id; configure an env "
                                    "of your own where you make it")
        owned = not isinstance(env, gym.Env)
        played = env() if owned else env
        if not isinstance(played, gym.Env):
            if owned and callable(getattr(played, "close", None)):
                played.close()
            raise OfflineLLMRLError(
                "evaluate: env must be an env id, a gymnasium env or a function that makes "
                f"one, not {type(played if owned else env).__name__}")
    try:
        check_protocol_env(played)
        return evaluate_policy(policy, played, episodes, seed, STYLE_HEADWAYS[style])
    finally:
        if owned:
            played.close()
