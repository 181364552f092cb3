"""SB3 training runs: a run folder with the model, its exact config, logs and checkpoints."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

from offline_llmrl import rewards as R
from offline_llmrl.backends import BACKENDS, make_backend
from offline_llmrl.cache import CachedBackend, DecisionCache
from offline_llmrl.env import make_env, make_raw_env
from offline_llmrl.paths import cache_path, data_dir
from offline_llmrl.prompts import PromptTemplate

ALGOS = {"dqn": DQN, "ppo": PPO}
CSV_FIELDS = ("episode", "timesteps", "env_return", "shaped_return", "length", "llm_agreement",
              "llm_invalid", "lane_changes", "mean_speed", "collision", "wall_s")


class RunError(ValueError):
    """A run that cannot start; nothing has been written."""


@dataclass
class TrainConfig:
    """Everything that defines a run; written to the run folder as ``config.yml``."""

    env_id: str = "highway-fast-v0"  # highway-env id
    algo: str = "dqn"  # dqn | ppo
    backend: str = "rules"  # none | rules | llama | openai
    reward: str = "combined"  # env | absolute | next-best | combined | proxy
    objective: str = "conservative"  # proxy reward: prompts/proxy/<objective>/
    proxy_weights: dict[str, float] = field(default_factory=dict)  # proxy reward: env, proxy
    prompt: str = "default"  # prompt variant name or folder
    scene: str | None = None  # scene text: paper | compact; None: the variant's own
    timesteps: int = 20000  # environment steps to train for
    seed: int = 0
    env_config: dict[str, Any] = field(default_factory=dict)  # highway-env config overrides
    hyperparams: dict[str, Any] = field(default_factory=dict)  # overrides of configs/<algo>.yml
    weights: dict[str, float] = field(default_factory=dict)  # a, b, c of the combined reward
    backend_options: dict[str, Any] = field(default_factory=dict)  # model path, threads, ...
    cache: bool = True  # the SQLite decision cache
    overlap: bool = True  # LLM call in a worker thread while the env steps
    checkpoint_every: int = 5000  # steps between checkpoints (0: none)
    torch_threads: int = 1  # the MLPs are tiny: one thread leaves the other cores to env and LLM
    progress_bar: bool = True

    def validate(self) -> None:
        if self.algo not in ALGOS:
            raise RunError(f"unknown algo {self.algo!r}; choose one of {', '.join(ALGOS)}")
        if self.backend not in BACKENDS:
            raise RunError(f"unknown backend {self.backend!r}; choose one of {', '.join(BACKENDS)}")
        if self.reward not in R.REWARDS:
            raise RunError(f"unknown reward {self.reward!r}; choose one of {', '.join(R.REWARDS)}")
        if self.timesteps <= 0:
            raise RunError(f"--timesteps must be a positive number of steps, got {self.timesteps}")
        if (R.needs_llm(self.reward) or self.reward == "proxy") and self.backend == "none":
            raise RunError(f"--reward {self.reward} needs an LLM: pass --backend rules, llama or openai")
        if self.reward == "proxy":
            from offline_llmrl.proxy import Objective, proxy_weights

            Objective.load(self.objective)
            proxy_weights(self.proxy_weights)
        PromptTemplate.load(self.prompt, self.scene)
        make_raw_env(self.env_id, self.env_config).close()


def hyperparams(algo: str, env_id: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    table = yaml.safe_load((data_dir("configs") / f"{algo}.yml").read_text())
    hp = dict(table.get("default", {}))
    hp.update(table.get(env_id) or {})
    hp.update(overrides or {})
    return hp


def build_backend(cfg: TrainConfig):
    style = PromptTemplate.load(cfg.prompt, cfg.scene).style
    backend = make_backend(cfg.backend, style=style, **cfg.backend_options)
    if backend is not None and cfg.cache and cfg.backend != "rules":
        backend = CachedBackend(backend, DecisionCache(cache_path()))
    return backend


def build_env(cfg: TrainConfig, backend=None):
    if cfg.reward == "proxy":
        from offline_llmrl.proxy import make_proxy_env

        return make_proxy_env(cfg, backend)
    return make_env(cfg.env_id, cfg.env_config, backend, cfg.reward,
                    PromptTemplate.load(cfg.prompt, cfg.scene), cfg.weights or None, cfg.overlap)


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
    out = Path(out)
    if resume:
        if not (out / "config.yml").exists() or not (out / "model.zip").exists():
            raise RunError(f"{out} is not a run folder (no config.yml and model.zip) to resume")
    elif out.exists() and any(out.iterdir()):
        raise RunError(f"{out} already holds files; pick a new --out or pass --resume {out}")
    cfg.validate()
    out.mkdir(parents=True, exist_ok=True)
    if cfg.torch_threads > 0:
        import torch

        torch.set_num_threads(cfg.torch_threads)
    # the proxy reward builds its own episode judge; no per-step backend
    backend = None if cfg.reward == "proxy" else build_backend(cfg)
    env = build_env(cfg, backend)
    algo = ALGOS[cfg.algo]
    if resume:
        model = algo.load(out / "model.zip", env=env, tensorboard_log=str(out / "tb"))
    else:
        (out / "config.yml").write_text(yaml.safe_dump(asdict(cfg), sort_keys=False))
        model = algo(env=env, seed=cfg.seed, tensorboard_log=str(out / "tb"), verbose=0,
                     **hyperparams(cfg.algo, cfg.env_id, cfg.hyperparams))
    with (out / "command.txt").open("a") as fh:
        fh.write(" ".join(argv or sys.argv) + "\n")
    callbacks: list[BaseCallback] = [EpisodeLog(out / "episodes.csv")]
    if cfg.checkpoint_every > 0:
        callbacks.append(CheckpointCallback(cfg.checkpoint_every, str(out / "checkpoints"),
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
        model.save(out / "model.zip")
        env.close()
    wall = time.perf_counter() - t0
    summary = {
        "run": str(out),
        "timesteps": int(model.num_timesteps),
        "episodes": callbacks[0].episodes,
        "wall_s": round(wall, 2),
        "interrupted": interrupted,
    }
    summary.update(_csv_summary(out / "episodes.csv"))
    stats = getattr(getattr(backend, "backend", backend), "stats", None) or {}  # under the cache
    summary.update({f"llm_{k}": v for k, v in stats.items()})
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _csv_summary(path: Path) -> dict[str, float | None]:
    if not path.exists():
        return {}
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    last = rows[-20:]

    def mean(key: str) -> float | None:
        vals = [float(r[key]) for r in last if r[key] not in ("", "nan")]
        return round(sum(vals) / len(vals), 4) if vals else None

    return {"last20_env_return": mean("env_return"), "last20_shaped_return": mean("shaped_return"),
            "last20_llm_agreement": mean("llm_agreement"), "last20_collision": mean("collision")}


def load_run(run: Path) -> tuple[TrainConfig, Path]:
    run = Path(run)
    cfg_file, model_file = run / "config.yml", run / "model.zip"
    if not cfg_file.exists() or not model_file.exists():
        raise RunError(f"{run} is not a run folder (needs config.yml and model.zip); "
                       "make one with `offline-llmrl train --out DIR`")
    return TrainConfig(**yaml.safe_load(cfg_file.read_text())), model_file
