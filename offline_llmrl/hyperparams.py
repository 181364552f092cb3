"""The values an SB3 hyperparameter may take: checked before a run folder exists.

SB3 takes ``gamma: 2.0`` or ``batch_size: 0`` without a word and trains on nonsense, and a
string where a number belongs fails deep inside with a traceback. ``check_hyperparams`` refuses
both in one line that names the key, the value and what is allowed. YAML reads ``1e9`` (no dot)
as a string; a string that reads as a number is taken as that number. ``check_learning_starts``
refuses a DQN that would never learn in its ``--timesteps``; ``check_frequencies`` an env config
whose policy frequency is above its simulation frequency (no frame simulated per step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from offline_llmrl.env import EnvError, default_config
from offline_llmrl.errors import OfflineLLMRLError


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


def _net_arch(where: str, arch: Any) -> None:
    layers = arch.get("pi", []) + arch.get("vf", []) + arch.get("qf", []) \
        if isinstance(arch, dict) and set(arch) <= {"pi", "vf", "qf"} else arch
    if not isinstance(layers, list) or not all(
            POSITIVE_INT.ok(n) for n in layers):
        raise _fail(where, "policy_kwargs.net_arch", arch,
                    "a list of layer widths, each a whole number at least 1 (e.g. [256, 256]), "
                    "or {pi: [...], vf: [...]}")


def check_hyperparams(hp: dict[str, Any], where: str = "--hyperparams") -> dict[str, Any]:
    """``hp`` with numeric strings read as numbers; a value out of its type or range is a
    ``HyperparamError``. Keys are checked against SB3's signature before (``train.hyperparams``)."""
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
            if value not in DEVICES:
                raise _fail(where, key, value, f"one of {', '.join(DEVICES)}")
        elif key == "train_freq":
            v = _number(value)
            unit_form = (isinstance(v, list) and len(v) == 2 and POSITIVE_INT.ok(_number(v[0]))
                         and v[1] in TRAIN_FREQ_UNITS)
            if not (POSITIVE_INT.ok(v) or unit_form):
                raise _fail(where, key, value, "a whole number at least 1, or [n, step|episode]")
            out[key] = int(v) if not unit_form else (int(_number(v[0])), v[1])
        elif key == "policy_kwargs":
            if not isinstance(value, dict):
                raise _fail(where, key, value, "a mapping (e.g. {net_arch: [256, 256]})")
            unknown = sorted(set(value) - set(POLICY_KWARGS))
            if unknown:
                raise _fail(where, f"policy_kwargs.{unknown[0]}", value[unknown[0]],
                            f"one of the keys {', '.join(POLICY_KWARGS)}")
            if "net_arch" in value:
                _net_arch(where, value["net_arch"])
        elif key in ("replay_buffer_kwargs", "rollout_buffer_kwargs"):
            if value is not None and not isinstance(value, dict):
                raise _fail(where, key, value, "a mapping")
        elif key in SET_BY_THE_RUN:
            raise HyperparamError(f"{where}: {key} is chosen by the run (the deferred reward "
                                  "needs its own buffer); leave it out")
    return out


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


def check_frequencies(env_id: str, config: dict[str, Any] | None = None) -> None:
    """highway-env simulates ``simulation_frequency // policy_frequency`` frames per step: a
    policy frequency above the simulation's moves nothing (no step, no crash)."""
    merged = {**default_config(env_id), **(config or {})}
    sim, pol = merged.get("simulation_frequency"), merged.get("policy_frequency")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (sim, pol)):
        return
    if pol > sim:
        raise EnvError(f"{env_id} config policy_frequency={_fmt(pol)} is above "
                       f"simulation_frequency={_fmt(sim)}: each step would simulate no frame "
                       "(nothing moves, nothing crashes); keep policy_frequency at or below "
                       "simulation_frequency")
