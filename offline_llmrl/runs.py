"""The run folder: its file names, its config, its trained policy, and whether it is finished.

A run folder (rl-zoo3 style) holds ``config.yml``, ``command.txt``, ``model.zip``,
``checkpoints/``, ``episodes.csv``, ``summary.json``, TensorBoard logs in ``tb/`` and, once
evaluated by a grid, ``eval.json``. A released run (``experiments.release``) keeps
``config.yml``, ``summary.json``, ``eval.json`` and ``episodes.csv.gz``, and ``model.zip`` for a
few seeds a cell.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm

from offline_llmrl.config import STUDENT_FILE, RunError, TrainConfig

ALGOS: dict[str, type[BaseAlgorithm]] = {"dqn": DQN, "ppo": PPO}
Policy = Callable[[Any], int]


def load_algo(algo: str, path: Path, **kwargs: Any) -> BaseAlgorithm:
    """``ALGOS[algo].load``; a DQN saved with n-step returns keeps them (its saved replay
    buffer class and kwargs), so SB3's warning that ``n_steps`` is ignored on load is noise."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom")
        return ALGOS[algo].load(path, **kwargs)


@dataclass(frozen=True)
class RunFolder:
    path: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))

    @property
    def config_file(self) -> Path:
        return self.path / "config.yml"

    @property
    def model_file(self) -> Path:
        return self.path / "model.zip"

    @property
    def command_file(self) -> Path:
        return self.path / "command.txt"

    @property
    def episodes_file(self) -> Path:
        return self.path / "episodes.csv"

    @property
    def episodes_gz_file(self) -> Path:
        """``episodes.csv`` gzipped, as a release keeps it."""
        return self.path / "episodes.csv.gz"

    def episode_rows(self) -> list[dict[str, str]]:
        """The rows of ``episodes.csv``, else of a release's ``episodes.csv.gz``; [] where the
        run has neither."""
        if self.episodes_file.is_file():
            text = self.episodes_file.read_text()
        elif self.episodes_gz_file.is_file():
            text = gzip.decompress(self.episodes_gz_file.read_bytes()).decode()
        else:
            return []
        return list(csv.DictReader(io.StringIO(text)))

    @property
    def summary_file(self) -> Path:
        return self.path / "summary.json"

    @property
    def eval_file(self) -> Path:
        return self.path / "eval.json"

    @property
    def student_file(self) -> Path:
        return self.path / STUDENT_FILE

    @property
    def labels_file(self) -> Path:
        """The reward student's counters and budget, beside ``reward_student.pt``."""
        return self.path / "reward_student.json"

    @property
    def checkpoints(self) -> Path:
        return self.path / "checkpoints"

    @property
    def tb(self) -> Path:
        return self.path / "tb"

    @property
    def replay_buffer_file(self) -> Path:
        return self.path / "replay_buffer.pkl"

    def checkpoint_model(self, steps: int) -> Path:
        return self.checkpoints / f"model_{steps}_steps.zip"

    def checkpoint_buffer(self, steps: int) -> Path:
        return self.checkpoints / f"model_replay_buffer_{steps}_steps.pkl"

    def checkpoint_meta(self, steps: int) -> Path:
        return self.checkpoints / f"model_{steps}_steps.json"

    def checkpoint_student(self, steps: int) -> Path:
        return self.checkpoints / f"reward_student_{steps}_steps.pt"

    def checkpoint_labels(self, steps: int) -> Path:
        return self.checkpoints / f"reward_student_{steps}_steps.json"

    def newest_checkpoint(self) -> int | None:
        """The step of the newest complete checkpoint (its model and its record are there)."""
        steps = [int(m.group(1)) for p in self.checkpoints.glob("model_*_steps.zip")
                 if (m := re.fullmatch(r"model_(\d+)_steps\.zip", p.name))]
        done = [n for n in steps if self.checkpoint_meta(n).is_file()]
        return max(done) if done else None

    def is_run(self, allow_checkpoint: bool = False) -> bool:
        """Trained at least once: ``config.yml`` and ``model.zip`` (or, killed before it saved
        one, a complete checkpoint) are there."""
        if not self.config_file.is_file():
            return False
        return self.model_file.is_file() or (allow_checkpoint and self.newest_checkpoint() is not None)

    def holds_other_files(self) -> bool:
        """Anything but what a start that failed leaves (no model, no checkpoint)."""
        if not self.path.is_dir():
            return False
        litter = {self.config_file.name, self.command_file.name, self.episodes_file.name,
                  self.summary_file.name, self.tb.name, self.checkpoints.name}
        if self.model_file.exists() or (self.checkpoints.is_dir() and any(self.checkpoints.iterdir())):
            return True
        return any(p.name not in litter for p in self.path.iterdir())

    def is_finished(self) -> bool:
        """Trained and evaluated: ``model.zip`` and ``eval.json`` are there."""
        return self.model_file.is_file() and self.eval_file.is_file()

    def is_evaluated(self) -> bool:
        """Its results are there: ``eval.json``, written once the run is trained and evaluated
        (a release keeps it for every run, and ``model.zip`` for a few seeds a cell)."""
        return self.eval_file.is_file()

    def require(self) -> RunFolder:
        if not self.is_run() and self.config_file.is_file() and self.is_evaluated():
            raise RunError(f"{self.path} is a released run without its model.zip (a release "
                           "keeps the models of each cell's 3 lowest seeds); use one of those, "
                           "or train this seed again with `offline-llmrl experiment GRID --seeds N`")
        if not self.is_run():
            raise RunError(f"{self.path} is not a run folder (needs config.yml and model.zip); "
                           "make one with `offline-llmrl train --out DIR`")
        return self

    def saved_config(self) -> dict[str, Any]:
        """``config.yml`` as written (old folders: the flat layout)."""
        try:
            return yaml.safe_load(self.config_file.read_text()) or {}
        except yaml.YAMLError:
            raise RunError(f"{self.config_file}: not valid YAML; the run folder is damaged") from None

    def load_config(self) -> TrainConfig:
        data = self.saved_config()
        reward = data.get("reward")
        if isinstance(reward, dict) and "credit" not in reward:
            reward["credit"] = "last"  # written before proxy credit had a choice
        data.setdefault("sim", "highway-env")  # written before the sim setting: highway-env
        data.setdefault("eval_sim", "highway-env")
        return TrainConfig.from_dict(data, where=str(self.config_file))

    def load_model(self, cfg: TrainConfig | None = None, **kwargs: Any) -> BaseAlgorithm:
        cfg = cfg or self.load_config()
        return load_algo(cfg.algo, self.model_file, **kwargs)

    def policy(self, cfg: TrainConfig | None = None) -> Policy:
        """The trained agent as ``obs -> action``, deterministic, on the CPU."""
        model = self.load_model(cfg, device="cpu")
        return lambda obs: int(model.predict(obs, deterministic=True)[0])

    def read_json(self, path: Path) -> dict[str, Any] | None:
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None

    def summary(self) -> dict[str, Any] | None:
        return self.read_json(self.summary_file)

    def evaluation(self) -> dict[str, Any] | None:
        return self.read_json(self.eval_file)

    def episodes_summary(self, last: int = 20) -> dict[str, float | None]:
        """Means over the last ``last`` training episodes of ``episodes.csv`` (or .csv.gz)."""
        rows = self.episode_rows()
        if not rows:
            return {}
        tail = rows[-last:]

        def mean(key: str) -> float | None:
            vals = [float(r[key]) for r in tail if r.get(key) not in (None, "", "nan")]
            return round(sum(vals) / len(vals), 4) if vals else None

        return {f"last{last}_env_return": mean("env_return"),
                f"last{last}_shaped_return": mean("shaped_return"),
                f"last{last}_llm_agreement": mean("llm_agreement"),
                f"last{last}_collision": mean("collision")}
