"""offline-llmrl: RL driving agents whose reward is shaped by a local language model.

The public API, for a training loop of your own (``offline_llmrl.api``):

- ``make_env(env_id, backend=..., reward=..., prompt=..., llm_budget=..., **options)``: the
  training env of ``offline-llmrl train``, the amortized reward included;
- ``make_backend(name, prompt=..., **options)``: a decision backend as ``train`` builds it;
- ``evaluate(agent, env, ...)``: the held-out evaluation protocol for a run folder, an SB3
  model or any ``obs -> action`` callable, on an env id or an env of your own;
- ``make_config(...)``: the checked ``TrainConfig`` behind them;
- ``train(cfg, out)``: trains a ``TrainConfig`` into the run folder ``out``, as
  ``offline-llmrl train`` does (the module is ``offline_llmrl.training``);
- ``TrainConfig``: everything that defines a run, as its ``config.yml`` records it;
- ``DeferredLabels``: the SB3 callback that writes late answers into the stored rewards
  (DQN's replay buffer, PPO's rollout before its advantages), finding the env's shaping
  wrappers itself;
- ``DeferredRolloutBuffer``: PPO's rollout buffer with the hook ``DeferredLabels`` installs;
- ``OfflineLLMRLError``: the base of every error a user can fix.

They are imported on first use, so ``import offline_llmrl`` stays light. The evaluation
protocol's own names (``EVAL_SEED``, ``EVAL_EPISODES``, ``evaluate_policy``, ``evaluate_run``,
...) live in ``offline_llmrl.evaluation``, the way SB3 keeps ``evaluate_policy`` in
``stable_baselines3.common.evaluation``.
"""

from __future__ import annotations

import importlib
import os
import sys
import types
import warnings
from typing import TYPE_CHECKING, Any

# llama.cpp's OpenMP threads spin while waiting; beside torch and the env on few cores that
# spinning starves the other threads (measured 7x slower prefill), so they sleep instead.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"

__all__ = ["DeferredLabels", "DeferredRolloutBuffer", "OfflineLLMRLError", "TrainConfig",
           "__version__", "evaluate", "make_backend", "make_config", "make_env", "train"]

if TYPE_CHECKING:
    from offline_llmrl.api import evaluate, make_backend, make_config, make_env
    from offline_llmrl.config import TrainConfig
    from offline_llmrl.errors import OfflineLLMRLError
    from offline_llmrl.training import DeferredLabels, DeferredRolloutBuffer, train

_LAZY = {"evaluate": "offline_llmrl.api", "make_env": "offline_llmrl.api",
         "make_backend": "offline_llmrl.api", "make_config": "offline_llmrl.api",
         "DeferredLabels": "offline_llmrl.training",
         "DeferredRolloutBuffer": "offline_llmrl.training", "train": "offline_llmrl.training",
         "TrainConfig": "offline_llmrl.config", "OfflineLLMRLError": "offline_llmrl.errors"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


# old module names, still importable (with a DeprecationWarning) until the next release
_RENAMED_MODULES = {"offline_llmrl.train": "offline_llmrl.training"}


class _RenamedModule(types.ModuleType):
    """An old module name: each name read from it comes from the new module, with a one-line
    ``DeprecationWarning``, so ``from offline_llmrl.train import X`` and the SB3 model zips that
    pickled ``offline_llmrl.train.DeferredRolloutBuffer`` still load. Registered in
    ``sys.modules`` ahead of any import, the import system never sets it on the package:
    ``offline_llmrl.train`` stays the function."""

    def __init__(self, name: str, new: str) -> None:
        super().__init__(name, f"Renamed to {new}; read from there until the next release.")
        self.__dict__["_new"] = new

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):  # the import system's and tools' probes: no warning
            raise AttributeError(f"module {self.__name__!r} has no attribute {attr!r}")
        new = self.__dict__["_new"]
        warnings.warn(f"{self.__name__} is now {new}; {self.__name__} is read as {new} until "
                      "the next release", DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(new), attr)

    def __dir__(self) -> list[str]:
        return dir(importlib.import_module(self.__dict__["_new"]))


for _old, _new in _RENAMED_MODULES.items():
    sys.modules.setdefault(_old, _RenamedModule(_old, _new))
del _old, _new
