"""The builders of a run's env: its backend, reward student, judge and training env.

``training.train`` and the public ``offline_llmrl.make_env`` compose a run's env from the same
functions, in the same order: ``build_backend`` (the per-step decision backend, under the
decision cache), ``build_labeller`` (the reward student and its LLM budget, for a model backend
under a budget below 1) and ``build_env`` (the shaped env of a per-step reward, or the proxy env
of an episode reward with its judge; several envs stepped together share one LLM worker pool).
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from offline_llmrl.backends import LLM_BACKENDS, Backend, backend_from_name
from offline_llmrl.cache import CachedBackend, DecisionCache
from offline_llmrl.config import TrainConfig, llm_options
from offline_llmrl.env import make_raw_env
from offline_llmrl.fastsim import EnvPoolBatch
from offline_llmrl.paths import cache_path
from offline_llmrl.probe import sample_states
from offline_llmrl.rewards.amortized import AmortizedLabeller, student_identity
from offline_llmrl.rewards.judges import make_judge
from offline_llmrl.rewards.objectives import Objective
from offline_llmrl.rewards.proxy import make_proxy_env
from offline_llmrl.rewards.settings import FAITHFUL
from offline_llmrl.rewards.shaping import make_shaped_env
from offline_llmrl.rewards.student import RewardStudent, n_features, shipped_student


def build_backend(cfg: TrainConfig) -> Backend | None:
    """The per-step decision backend of a run (under the decision cache where it pays)."""
    llm = cfg.llm
    backend = backend_from_name(llm.backend, style=cfg.template.style,
                                **llm_options(llm.backend, llm.prompt, llm.options))
    if backend is not None and llm.cache and llm.backend in LLM_BACKENDS:
        backend = CachedBackend(backend, DecisionCache(cache_path()))
    return backend


def build_labeller(cfg: TrainConfig, backend: Backend | None,
                   start_from: Path | None = None, resumed: bool = False,
                   progress: bool = True) -> AmortizedLabeller | None:
    """The reward student and its LLM budget, for a model backend under a budget below 1.

    ``start_from``: a ``reward_student.pt`` to continue (the run's own on resume, or
    ``--reward-student RUN``); it must have learned the same backend, model and prompt. Without
    one, the student shipped for this identity (``llm.student: shipped``, the default;
    ``models/students/``), shown faithful by its held-out agreement; where none is shipped (or
    with ``llm.student: fresh``) an untrained one, which a warm-up of the model's own labels
    fits before training (``llm.warmup_labels``; ``DEFAULT_WARMUP`` where none is shipped).
    ``resumed``: the run's own student, so no warm-up (its counters say whether it is faithful).
    """
    if backend is None or not cfg.llm.amortized(cfg.reward.spec):
        return None
    mode = cfg.reward.spec.mode
    identity = student_identity(backend, cfg.template, mode)
    shipped = start_from is None and cfg.llm.starts_shipped
    if shipped:
        start_from = shipped_student(identity)  # pre-fit for the bundled model and its prompt
    origin = ("fresh" if start_from is None
              else f"shipped {start_from.name}" if shipped else str(start_from))
    student = (RewardStudent.load(start_from, identity) if start_from is not None
               else RewardStudent(identity, seed=cfg.seed, n_features=n_features(cfg.template)))
    faithful = False
    if start_from is not None and not resumed:
        faithful = shown_faithful(start_from)
    labeller = AmortizedLabeller(backend, student, cfg.template, budget=cfg.llm.share,
                                 audit=cfg.llm.audit, seed=cfg.seed, stand_in=cfg.llm.stand_in,
                                 pace=cfg.llm.pace, parallel=cfg.llm.parallel,
                                 faithful=faithful, origin=origin)
    n = cfg.llm.warmup_for(started=start_from is not None)
    if n and not resumed:
        scenes = sample_states(n, seed=cfg.seed, env_id=cfg.env_id)
        labeller.warm_up([cfg.template.render(sc, None, mode) for sc in scenes],
                         progress=progress)
    return labeller


def shown_faithful(student_file: Path) -> bool:
    """A saved student was shown faithful: a shipped one by the held-out agreement of its
    report (``<file>.report.json``), a run's by the counters saved beside it."""
    report = student_file.with_suffix(".report.json")
    if report.is_file():
        agreement = json.loads(report.read_text()).get("held_out_agreement")
        return agreement is not None and agreement >= FAITHFUL
    counters = student_file.with_suffix(".json")
    if counters.is_file():
        return bool(json.loads(counters.read_text()).get("trusted", False))
    return False


def build_env(cfg: TrainConfig, backend: Backend | None = None,
              labeller: AmortizedLabeller | None = None) -> gym.Env | VecEnv:
    """The training env of ``cfg``'s reward: per step with ``backend``, or per episode with a judge.

    ``n_envs`` above 1: that many, stepped together in one process (``DummyVecEnv``; SB3 seeds
    env i with seed + i), sharing the backend through one worker pool so their LLM requests are
    in flight together: one worker for an in-process model, which answers them as a queue, and
    one per env for a server that answers requests in parallel.

    ``cfg.sim`` ``envpool``: EnvPool's C++ port trains; n envs are one EnvPool batch, stepped
    in one call (``BatchedVecEnv``), each under its own wrappers as in ``DummyVecEnv``.
    """
    if cfg.n_envs > 1:
        pool = None
        # the wrappers' own test for a worker thread; an amortized run asks through its labeller
        if (backend is not None and labeller is None and cfg.llm.overlap
                and getattr(backend, "overlaps", False)):
            workers = cfg.n_envs if getattr(backend, "parallel", False) else 1
            pool = ThreadPoolExecutor(workers, thread_name_prefix="llm")
        if cfg.sim == "envpool":
            batch = EnvPoolBatch(cfg.env_id, cfg.env_config, cfg.n_envs, cfg.seed)
            venv = BatchedVecEnv([partial(_one_env, cfg, backend, labeller, pool, batch.slot(i))
                                  for i in range(cfg.n_envs)], batch)
        else:
            venv = DummyVecEnv([lambda: _one_env(cfg, backend, labeller, pool)] * cfg.n_envs)
        return _ClosingPool(venv, pool) if pool is not None else venv
    return _one_env(cfg, backend, labeller)


class BatchedVecEnv(DummyVecEnv):
    """SB3's ``DummyVecEnv`` over the slots of one ``EnvPoolBatch``, each under its own
    wrappers: every step is one EnvPool call for all envs, then each env's wrappers (shaping,
    ``Monitor``) run on its part, so episode returns and lengths, late labels and their
    corrections are per env exactly as in ``DummyVecEnv``."""

    def __init__(self, env_fns: list, batch: EnvPoolBatch) -> None:
        super().__init__(env_fns)
        self.batch = batch

    def step_wait(self):  # noqa: ANN201
        self.batch.step_all(np.asarray(self.actions))
        return super().step_wait()

    def close(self) -> None:
        super().close()
        self.batch.close()


def shaped_envs(env: gym.Env | VecEnv) -> list[Any]:
    """The per-env shaping wrappers of a training env, vectorized or not, in env order."""
    while isinstance(env, VecEnvWrapper):
        env = env.venv
    return list(env.envs) if isinstance(env, DummyVecEnv) else [env]


class _ClosingPool(VecEnvWrapper):
    """A vectorized env that shuts its shared LLM worker pool down when it closes."""

    def __init__(self, venv: VecEnv, pool: ThreadPoolExecutor) -> None:
        super().__init__(venv)
        self.pool = pool

    def reset(self):  # noqa: ANN201
        return self.venv.reset()

    def step_wait(self):  # noqa: ANN201
        return self.venv.step_wait()

    def close(self) -> None:
        self.venv.close()
        self.pool.shutdown(wait=True, cancel_futures=True)


def _one_env(cfg: TrainConfig, backend: Backend | None, labeller: AmortizedLabeller | None,
             pool: ThreadPoolExecutor | None = None, raw: gym.Env | None = None) -> gym.Env:
    if raw is None:
        raw = make_raw_env(cfg.env_id, cfg.env_config, sim=cfg.sim, seed=cfg.seed)
    if cfg.reward.spec.per == "episode":
        objective = Objective.load(cfg.reward.objective)
        judge = make_judge(cfg.llm.backend, objective, cfg.llm.options, cache=cfg.llm.cache)
        objective = getattr(judge, "objective", None) or objective  # the bundled judge's prompt
        # a model judge answers in a worker while the next episode runs
        worker = cfg.llm.backend in LLM_BACKENDS and cfg.llm.overlap
        return make_proxy_env(cfg.env_id, cfg.env_config, judge, objective,
                              cfg.reward.proxy_weights, credit=cfg.reward.credit,
                              judge_worker=worker, raw=raw)
    return make_shaped_env(cfg.env_id, cfg.env_config, backend, cfg.reward.name, cfg.template,
                           cfg.reward.weights or None, cfg.llm.overlap, labeller=labeller,
                           pool=pool, raw=raw)
