"""The values an SB3 hyperparameter may take: checked before a run folder exists.

SB3 takes ``gamma: 2.0`` or ``batch_size: 0`` without a word and trains on nonsense, and a
string where a number belongs fails deep inside with a traceback. ``check_hyperparams`` refuses
both in one line that names the key, the value and what is allowed. YAML reads ``1e9`` (no dot)
as a string; a string that reads as a number is taken as that number. ``check_learning_starts``
refuses a DQN that would never learn in its ``--timesteps``. Given the algorithm (and the number
of envs), ``check_hyperparams`` also holds the values to what SB3 would refuse only after the
run folder exists: the policy settings that algorithm's policy takes, the buffer and optimizer
settings, and the relations between values (PPO's advantage normalization needs a batch of 2
and a rollout of 2 steps; DQN's ``optimize_memory_usage`` no timeout handling). ``run_hyperparams``
is what a run trains with: ``configs/<algo>.yml`` under the overrides. ``check_frequencies``
(an env config whose policy frequency is above its simulation frequency) is one part of
``env_settings.check_settings``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import yaml

from offline_llmrl.env_settings import check_frequencies as check_frequencies
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.paths import data_dir


class HyperparamError(OfflineLLMRLError):
    """A hyperparameter value SB3 cannot train with; one line naming the key and the range."""


@dataclass(frozen=True)
class Num:
    """A number in ``[lo, hi]`` (``lo_open``: above ``lo``); ``whole``: an integer."""

    lo: float = -math.inf
    hi: float = math.inf
    whole: bool = False
    lo_open: bool = False
    also: tuple[Any, ...] = ()  # other values allowed as they are (None, -1, ...)

    def describe(self) -> str:
        kind = "a whole number" if self.whole else "a number"
        parts = []
        if self.lo > -math.inf:
            parts.append(f"{'above' if self.lo_open else 'at least'} {_fmt(self.lo)}")
        if self.hi < math.inf:
            parts.append(f"at most {_fmt(self.hi)}")
        text = kind + (" " + " and ".join(parts) if parts else "")
        if self.also:
            text += " (or " + ", ".join("null" if a is None else repr(a) for a in self.also) + ")"
        return text

    def ok(self, v: Any) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return False
        if self.whole and float(v) != int(v):
            return False
        return (v > self.lo if self.lo_open else v >= self.lo) and v <= self.hi


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


POSITIVE_INT = Num(lo=1, whole=True)
SHARE = Num(lo=0.0, hi=1.0)
# key -> allowed values; both algorithms' keys (a key one algorithm lacks is refused before)
NUMBERS: dict[str, Num] = {
    "learning_rate": Num(lo=0.0, lo_open=True),
    "buffer_size": POSITIVE_INT,
    "learning_starts": Num(lo=0, whole=True),
    "batch_size": POSITIVE_INT,
    "tau": Num(lo=0.0, hi=1.0, lo_open=True),
    "gamma": SHARE,
    "gradient_steps": Num(lo=1, whole=True, also=(-1,)),
    "n_steps": POSITIVE_INT,
    "target_update_interval": POSITIVE_INT,
    "exploration_fraction": SHARE,
    "exploration_initial_eps": SHARE,
    "exploration_final_eps": SHARE,
    "max_grad_norm": Num(lo=0.0, lo_open=True),
    "stats_window_size": POSITIVE_INT,
    "n_epochs": POSITIVE_INT,
    "gae_lambda": SHARE,
    "clip_range": Num(lo=0.0, lo_open=True),
    "clip_range_vf": Num(lo=0.0, lo_open=True, also=(None,)),
    "ent_coef": Num(lo=0.0),
    "vf_coef": Num(lo=0.0),
    "sde_sample_freq": Num(lo=1, whole=True, also=(-1,)),
    "target_kl": Num(lo=0.0, lo_open=True, also=(None,)),
}
FLAGS = ("optimize_memory_usage", "normalize_advantage", "use_sde")
POLICIES = ("MlpPolicy",)  # the observation is a vector of kinematics
DEVICES = ("auto", "cpu", "cuda")
POLICY_KWARGS = ("net_arch", "normalize_images", "optimizer_kwargs", "ortho_init",
                 "log_std_init", "share_features_extractor")
# what each algorithm's MlpPolicy takes of them (DQN's QNetwork has no actor or critic)
ALGO_POLICY_KWARGS = {"dqn": ("net_arch", "normalize_images", "optimizer_kwargs"),
                      "ppo": POLICY_KWARGS}
# torch's Adam, SB3's optimizer: its settings but the learning rate (learning_rate sets it)
ADAM = {"betas": "betas", "eps": "eps", "weight_decay": "weight_decay", "amsgrad": "flag",
        "foreach": "flag", "maximize": "flag", "capturable": "flag", "differentiable": "flag",
        "fused": "flag", "decoupled_weight_decay": "flag"}
# the buffer settings a run may pass (SB3 sets the rest from the run)
BUFFER_KWARGS = {"replay_buffer_kwargs": ("handle_timeout_termination",),
                 "rollout_buffer_kwargs": ()}
SET_BY_THE_RUN = ("replay_buffer_class", "rollout_buffer_class")
TRAIN_FREQ_UNITS = ("step", "episode")


def _number(v: Any) -> Any:
    """A string that reads as a number (YAML's ``1e9``) as that number; anything else as is."""
    if isinstance(v, str):
        try:
            f = float(v)
        except ValueError:
            return v
        return int(f) if f.is_integer() and "." not in v and "e" not in v.lower() else f
    return v


def _fail(where: str, key: str, value: Any, allowed: str) -> HyperparamError:
    return HyperparamError(f"{where}: {key}={value!r} is not allowed; {key} must be {allowed}")


def _widths(layers: Any) -> bool:
    return isinstance(layers, list) and all(POSITIVE_INT.ok(n) for n in layers)


def _net_arch(where: str, arch: Any, algo: str | None = None) -> None:
    if algo == "dqn":
        if not _widths(arch):
            raise _fail(where, "policy_kwargs.net_arch", arch, "a list of layer widths for "
                        "DQN's Q-network, each a whole number at least 1 (e.g. [256, 256])")
        return
    split = isinstance(arch, dict) and arch and set(arch) <= {"pi", "vf"} \
        and all(_widths(v) for v in arch.values())
    if not (split or _widths(arch)):
        raise _fail(where, "policy_kwargs.net_arch", arch,
                    "a list of layer widths, each a whole number at least 1 (e.g. [256, 256]), "
                    "or {pi: [...], vf: [...]}")


def _optimizer(where: str, kwargs: Any) -> None:
    key = "policy_kwargs.optimizer_kwargs"
    if not isinstance(kwargs, dict):
        raise _fail(where, key, kwargs, "a mapping of Adam's settings (e.g. {eps: 1.0e-5})")
    for name, value in kwargs.items():
        path, kind = f"{key}.{name}", ADAM.get(name)
        if name == "lr":
            raise HyperparamError(f"{where}: {path} is set by learning_rate; leave it out")
        if kind is None:
            raise _fail(where, path, value, f"left out: Adam takes {', '.join(ADAM)}")
        value = _number(value)
        if kind == "flag" and not isinstance(value, bool):
            raise _fail(where, path, value, "true or false")
        if kind in ("eps", "weight_decay") and not Num(lo=0.0).ok(value):
            raise _fail(where, path, value, Num(lo=0.0).describe())
        if kind == "betas" and not (isinstance(value, list) and len(value) == 2 and all(
                Num(lo=0.0, hi=1.0).ok(_number(b)) and _number(b) < 1 for b in value)):
            raise _fail(where, path, value, "[beta1, beta2], each at least 0 and below 1")


def _policy_kwargs(where: str, value: Any, algo: str | None) -> None:
    if not isinstance(value, dict):
        raise _fail(where, "policy_kwargs", value, "a mapping (e.g. {net_arch: [256, 256]})")
    takes = ALGO_POLICY_KWARGS.get(algo, POLICY_KWARGS) if algo else POLICY_KWARGS
    unknown = sorted(set(map(str, value)) - set(takes))
    if unknown:
        raise _fail(where, f"policy_kwargs.{unknown[0]}", value.get(unknown[0]),
                    f"left out{f' for {algo.upper()}' if algo else ''}: its policy takes "
                    f"{', '.join(takes)}")
    if "net_arch" in value:
        _net_arch(where, value["net_arch"], algo)
    if "optimizer_kwargs" in value:
        _optimizer(where, value["optimizer_kwargs"])
    for flag in ("normalize_images", "ortho_init", "share_features_extractor"):
        if flag in value and not isinstance(value[flag], bool):
            raise _fail(where, f"policy_kwargs.{flag}", value[flag], "true or false")
    if "log_std_init" in value and not Num(lo=-20.0, hi=20.0).ok(_number(value["log_std_init"])):
        raise _fail(where, "policy_kwargs.log_std_init", value["log_std_init"],
                    Num(lo=-20.0, hi=20.0).describe())


def _buffer_kwargs(where: str, key: str, value: Any) -> None:
    if value is None:
        return
    takes = BUFFER_KWARGS[key]
    if not isinstance(value, dict):
        raise _fail(where, key, value, "a mapping" + (f" of {', '.join(takes)}" if takes else ""))
    for name, v in value.items():
        if name not in takes:
            what = f"one of {', '.join(takes)}" if takes else "none: the run sets them all"
            raise HyperparamError(f"{where}: {key}.{name} is not a setting the run passes on; "
                                  f"{key} takes {what}")
        if not isinstance(v, bool):
            raise _fail(where, f"{key}.{name}", v, "true or false")


def _cuda(where: str) -> None:
    import torch

    if not torch.cuda.is_available():
        raise HyperparamError(f"{where}: device='cuda' but torch sees no CUDA GPU here; use "
                              "device: auto or cpu")


def _relations(where: str, hp: dict[str, Any], algo: str | None, n_envs: int | None) -> None:
    """What SB3 asserts when it builds the model, which is after the run folder exists."""
    if algo == "ppo" and hp.get("normalize_advantage", True):
        batch, steps = hp.get("batch_size"), hp.get("n_steps")
        if isinstance(batch, int) and batch < 2:
            raise HyperparamError(f"{where}: batch_size={batch} is not allowed for PPO with "
                                  "advantage normalization (a batch of one has no spread); "
                                  "use batch_size at least 2, or normalize_advantage: false")
        if isinstance(steps, int) and n_envs is not None and steps * n_envs < 2:
            raise HyperparamError(f"{where}: n_steps={steps} with {n_envs} env gives a rollout "
                                  "of one step, too few to normalize advantages; use n_steps "
                                  "at least 2, more --n-envs, or normalize_advantage: false")
    buffer = hp.get("replay_buffer_kwargs") or {}
    if algo != "ppo" and hp.get("optimize_memory_usage") and buffer.get(
            "handle_timeout_termination", True):
        raise HyperparamError(f"{where}: optimize_memory_usage: true needs "
                              "replay_buffer_kwargs: {handle_timeout_termination: false} "
                              "(SB3's replay buffer cannot do both); set it, or drop "
                              "optimize_memory_usage")


def check_hyperparams(hp: dict[str, Any], where: str = "--hyperparams", algo: str | None = None,
                      n_envs: int | None = None) -> dict[str, Any]:
    """``hp`` with numeric strings read as numbers; a value out of its type or range is a
    ``HyperparamError``. Keys are checked against SB3's signature before (``training.hyperparams``).
    With ``algo`` (``dqn``, ``ppo``) and ``n_envs``, what that algorithm's policy and buffers
    take and the relations SB3 asserts are checked too."""
    if not isinstance(hp, dict):
        raise HyperparamError(f"{where}: expected a mapping of SB3 settings (key: value), got "
                              f"{hp!r}")
    out = dict(hp)
    for key, value in hp.items():
        if key in NUMBERS:
            rule = NUMBERS[key]
            value = _number(value)
            if value not in rule.also and not rule.ok(value):
                raise _fail(where, key, hp[key], rule.describe())
            if rule.whole and value not in rule.also:
                value = int(value)
            out[key] = value
        elif key in FLAGS:
            if not isinstance(value, bool):
                raise _fail(where, key, value, "true or false")
        elif key == "policy":
            if value not in POLICIES:
                raise _fail(where, key, value, f"one of {', '.join(POLICIES)}")
        elif key == "device":
            if not isinstance(value, str) or value not in DEVICES:
                raise _fail(where, key, value, f"one of {', '.join(DEVICES)}")
            if value == "cuda":
                _cuda(where)
        elif key == "train_freq":
            v = _number(value)
            unit_form = (isinstance(v, list) and len(v) == 2 and POSITIVE_INT.ok(_number(v[0]))
                         and v[1] in TRAIN_FREQ_UNITS)
            if not (POSITIVE_INT.ok(v) or unit_form):
                raise _fail(where, key, value, "a whole number at least 1, or [n, step|episode]")
            out[key] = int(v) if not unit_form else (int(_number(v[0])), v[1])
        elif key == "policy_kwargs":
            _policy_kwargs(where, value, algo)
        elif key in BUFFER_KWARGS:
            _buffer_kwargs(where, key, value)
        elif key in SET_BY_THE_RUN:
            raise HyperparamError(f"{where}: {key} is chosen by the run (the deferred reward "
                                  "needs its own buffer); leave it out")
    _relations(where, out, algo, n_envs)
    return out


def run_hyperparams(algo: str, env_id: str, overrides: dict[str, Any] | None = None,
                    per_episode: bool = False) -> dict[str, Any]:
    """What a run of ``algo`` on ``env_id`` trains with: ``configs/<algo>.yml``'s ``default``,
    its ``env_id`` entry, its ``proxy`` entry for a per-episode reward, then ``overrides``."""
    table = yaml.safe_load((data_dir("configs") / f"{algo}.yml").read_text()) or {}
    hp = dict(table.get("default") or {})
    hp.update(table.get(env_id) or {})
    if per_episode:
        hp.update(table.get("proxy") or {})
    hp.update(overrides if isinstance(overrides, dict) else {})
    return hp


def check_learning_starts(hp: dict[str, Any], timesteps: int, where: str = "--hyperparams") -> None:
    """DQN learns only after ``learning_starts`` steps: at or above ``timesteps`` it never takes
    a gradient step, and the untrained network would be saved and evaluated as trained."""
    starts = hp.get("learning_starts")
    if starts is None or isinstance(starts, bool) or not isinstance(starts, (int, float)):
        return
    if starts >= timesteps:
        raise HyperparamError(f"{where}: learning_starts={_fmt(starts)} is not below --timesteps "
                              f"{timesteps}: the agent would never learn; lower learning_starts "
                              "or train longer")
