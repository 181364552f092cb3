"""SB3 training runs: a run folder with the model, its exact config, logs and checkpoints."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

from offline_llmrl.backends import Backend, make_backend
from offline_llmrl.cache import CachedBackend, DecisionCache, unwrap
from offline_llmrl.config import RunError, TrainConfig
from offline_llmrl.paths import cache_path, data_dir
from offline_llmrl.rewards.judges import make_judge
from offline_llmrl.rewards.objectives import Objective
from offline_llmrl.rewards.proxy import make_proxy_env
from offline_llmrl.rewards.shaping import make_shaped_env
from offline_llmrl.runs import ALGOS, RunFolder

CSV_FIELDS = ("episode", "timesteps", "env_return", "shaped_return", "length", "llm_agreement",
              "llm_invalid", "lane_changes", "mean_speed", "collision", "wall_s")


def hyperparams(algo: str, env_id: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    table = yaml.safe_load((data_dir("configs") / f"{algo}.yml").read_text())
    hp = dict(table.get("default", {}))
    hp.update(table.get(env_id) or {})
    hp.update(overrides or {})
    return hp


def build_backend(cfg: TrainConfig) -> Backend | None:
    """The per-step decision backend of a run (under the decision cache where it pays)."""
    llm = cfg.llm
    backend = make_backend(llm.backend, style=cfg.template.style, **llm.options)
    if backend is not None and llm.cache and llm.backend != "rules":
        backend = CachedBackend(backend, DecisionCache(cache_path()))
    return backend


def build_env(cfg: TrainConfig, backend: Backend | None = None) -> gym.Env:
    """The training env of ``cfg``'s reward: per step with ``backend``, or per episode with a judge."""
    if cfg.reward.spec.per == "episode":
        objective = Objective.load(cfg.reward.objective)
        judge = make_judge(cfg.llm.backend, objective, cfg.llm.options, cache=cfg.llm.cache)
        return make_proxy_env(cfg.env_id, cfg.env_config, judge, objective, cfg.reward.proxy_weights)
    return make_shaped_env(cfg.env_id, cfg.env_config, backend, cfg.reward.name, cfg.template,
                           cfg.reward.weights or None, cfg.llm.overlap)


class EpisodeLog(BaseCallback):
    """Appends one CSV row per finished episode: raw and shaped return, agreement, collisions."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        self.t0 = time.perf_counter()
        self.episodes = 0
        new = not path.exists()
        self._fh = path.open("a", newline="")
        self._w = csv.DictWriter(self._fh, fieldnames=CSV_FIELDS)
        if new:
            self._w.writeheader()
        else:
            with path.open() as fh:
                self.episodes = max(sum(1 for _ in fh) - 1, 0)

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            st = info.get("episode_stats")
            if st is None:
                continue
            self.episodes += 1
            row = {"episode": self.episodes, "timesteps": self.num_timesteps,
                   "wall_s": round(time.perf_counter() - self.t0, 3), **st}
            self._w.writerow({k: row.get(k) for k in CSV_FIELDS})
            self._fh.flush()
            self.logger.record("episode/env_return", st["env_return"])
            self.logger.record("episode/shaped_return", st["shaped_return"])
            if not math.isnan(st["llm_agreement"]):
                self.logger.record("episode/llm_agreement", st["llm_agreement"])
        return True

    def _on_training_end(self) -> None:
        self._fh.close()


def train(cfg: TrainConfig, out: Path, resume: bool = False,
          argv: list[str] | None = None) -> dict[str, Any]:
    """Train (or continue) a run in ``out``; Ctrl-C saves what it has."""
    run = RunFolder(Path(out))
    if resume:
        if not run.is_run():
            raise RunError(f"{run.path} is not a run folder (no config.yml and model.zip) to resume")
    elif run.path.exists() and any(run.path.iterdir()):
        raise RunError(f"{run.path} already holds files; pick a new --out or pass --resume {run.path}")
    cfg.validate()
    if cfg.torch_threads > 0:
        import torch

        torch.set_num_threads(cfg.torch_threads)
    # the proxy reward builds its own episode judge; no per-step backend
    backend = None if cfg.reward.spec.per == "episode" else build_backend(cfg)
    env = build_env(cfg, backend)
    run.path.mkdir(parents=True, exist_ok=True)
    algo = ALGOS[cfg.algo]
    if resume:
        model = algo.load(run.model_file, env=env, tensorboard_log=str(run.tb))
    else:
        run.config_file.write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
        model = algo(env=env, seed=cfg.seed, tensorboard_log=str(run.tb), verbose=0,
                     **hyperparams(cfg.algo, cfg.env_id, cfg.hyperparams))
    with run.command_file.open("a") as fh:
        fh.write(" ".join(argv or sys.argv) + "\n")
    log = EpisodeLog(run.episodes_file)
    callbacks: list[BaseCallback] = [log]
    if cfg.checkpoint_every > 0:
        callbacks.append(CheckpointCallback(cfg.checkpoint_every, str(run.checkpoints),
                                            name_prefix="model"))
    interrupted = False
    t0 = time.perf_counter()
    try:
        model.learn(cfg.timesteps, callback=CallbackList(callbacks),
                    progress_bar=cfg.progress_bar, reset_num_timesteps=not resume,
                    tb_log_name=cfg.algo)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        model.save(run.model_file)
        env.close()
    summary = {
        "run": str(run.path),
        "timesteps": int(model.num_timesteps),
        "episodes": log.episodes,
        "wall_s": round(time.perf_counter() - t0, 2),
        "interrupted": interrupted,
    }
    summary.update(run.episodes_summary())
    stats = getattr(unwrap(backend), "stats", None) or {}
    summary.update({f"llm_{k}": v for k, v in stats.items()})
    run.summary_file.write_text(json.dumps(summary, indent=2))
    return summary
