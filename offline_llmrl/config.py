"""``TrainConfig``: everything that defines a run, written to its folder as ``config.yml``.

One set of defaults: the dataclasses below. The command line, the experiment grids and old run
folders all go through ``TrainConfig.from_dict``, which also reads the flat layout that run
folders had before the reward and LLM settings got their own sections.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import Any

from offline_llmrl.backends import BACKENDS, LLM_BACKENDS, NONE
from offline_llmrl.env import make_raw_env
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.fastsim import check_sim, default_sim
from offline_llmrl.hyperparams import check_hyperparams, run_hyperparams
from offline_llmrl.models import (
    ADAPTER_FILE,
    ADAPTER_PROMPTS,
    DEFAULT_PROMPT,
    adapter_file_for,
    default_adapter_path,
    default_model_path,
)
from offline_llmrl.prompts import PromptTemplate, current_name
from offline_llmrl.rewards import REWARDS, RewardSpec, reward_spec
from offline_llmrl.rewards.objectives import Objective
from offline_llmrl.rewards.settings import (
    DEFAULT_BUDGET,
    DEFAULT_CREDIT,
    DEFAULT_WARMUP,
    LEGACY_COLD,
    STAND_INS,
    check_audit_share,
    check_credit,
    check_pace,
    check_stand_in,
    proxy_weights,
)
from offline_llmrl.rewards.step import WEIGHTED

ALGO_NAMES = ("dqn", "ppo")
STUDENT_FILE = "reward_student.pt"  # in the run folder
FRESH = "fresh"  # ``llm.student``: an untrained student (its steps wait for the model)
SHIPPED = "shipped"  # ``llm.student`` (the default): the one pre-fit for the model and prompt


class RunError(OfflineLLMRLError):
    """A run that cannot start, or a folder that is not a run; nothing has been written."""


@dataclass
class RewardConfig:
    """What the agent is paid (``rewards.REWARDS``) and that reward's own settings."""

    name: str = "combined"  # env | absolute | next-best | combined | env-llm | proxy
    weights: dict[str, float] = field(default_factory=dict)  # combined: a, b, c, v_min, v_max
    objective: str = "conservative"  # proxy: prompts/proxy/<objective>/ or a folder
    proxy_weights: dict[str, float] = field(default_factory=dict)  # proxy: env, proxy
    credit: str = DEFAULT_CREDIT  # proxy: spread (every step of the episode) | last (its last)

    @property
    def spec(self) -> RewardSpec:
        return reward_spec(self.name)


@dataclass
class LLMConfig:
    """Who decides (or judges) and from which prompt."""

    backend: str = "rules"  # none | rules | lookahead | llama | openai | transformers
    prompt: str = "paper"  # prompt variant name or folder (``paper``: the paper's prompt)
    scene: str | None = None  # scene text: paper | compact; None: the variant's own
    options: dict[str, Any] = field(default_factory=dict)  # the backend's options: model, ...
    cache: bool = True  # the SQLite decision cache
    overlap: bool = True  # LLM call in a worker thread while the env steps
    budget: float | None = None  # share of steps that may call the model; None: 0.05 for a
    # model backend, every step for the rules backend; 1.0: the paper's way, every step
    audit: float = 0.01  # share of steps asked whatever the student says, to score it
    warmup_labels: int | None = None  # states from rollouts the model labels before training;
    # None: ``DEFAULT_WARMUP`` where no student is shipped for the model and prompt, else 0
    student: str | None = SHIPPED  # where the reward student starts: shipped (the one pre-fit
    # for the backend's model and prompt; where there is none, a warm-up of the model's labels);
    # fresh (untrained: every step waits for the model until the student is shown faithful);
    # or a run folder whose student to continue. None (older folders) reads as shipped
    stand_in: str = "none"  # what pays a step the model has not answered: none (nothing: the
    # step waits for the model) | rules | lookahead | twin (the prompt's deterministic driver);
    # only ever where asked for by name, and recorded with the run
    pace: str = "faithful"  # faithful: steps wait for the model until the student is shown
    # faithful, and again when its audits fall | budget: never wait (the former way)
    parallel: int = 1  # model requests in flight at once (a server: llama.cpp --parallel, vLLM)

    @property
    def student_folder(self) -> Path | None:
        """The run folder whose reward student to continue, if ``student`` names one."""
        return None if self.student in (None, FRESH, SHIPPED) else Path(self.student)

    @property
    def starts_shipped(self) -> bool:
        """The reward student starts from the one shipped for the model and prompt, if any."""
        return self.student in (None, SHIPPED)

    def warmup_for(self, started: bool) -> int:
        """The warm-up's label count: the one asked for, or where none is, ``DEFAULT_WARMUP``
        for a student that would otherwise start untrained under ``shipped``
        (``started``: a shipped or a run's student was found)."""
        if self.warmup_labels is not None:
            return int(self.warmup_labels)
        return 0 if started or self.student == FRESH else DEFAULT_WARMUP

    def amortized(self, reward: RewardSpec) -> bool:
        """The reward student answers most steps: a model backend under a budget below 1."""
        return reward.answers > 0 and self.backend in LLM_BACKENDS and self.share < 1.0

    @property
    def share(self) -> float:
        if self.budget is not None:
            return float(self.budget)
        return DEFAULT_BUDGET if self.backend in LLM_BACKENDS else 1.0


def _bundled(model: str | Path | None) -> bool:
    return model is None or Path(model).resolve() == default_model_path().resolve()


def default_prompt(prompt: str | None, backend: str, model: str | Path | None = None,
                   adapter: str | None = None) -> str:
    """The prompt when none is given: the one the shipped adapter learned where it is applied
    (``adapter-lookahead-conservative``; ``adapter-default`` for the rules-taught adapter), else
    ``paper`` (the paper's prompt, once named ``default``)."""
    if prompt is not None:
        return prompt
    if backend == "llama" and adapter != "none":
        if (adapter is not None or _bundled(model)) and default_adapter_path() is not None:
            return ADAPTER_PROMPTS.get(Path(adapter).name if adapter else ADAPTER_FILE,
                                       DEFAULT_PROMPT)
    return "paper"


def llm_options(backend: str, prompt: str | None, options: dict[str, Any]) -> dict[str, Any]:
    """The options a backend is built from: the bundled model with no adapter named gets the
    shipped adapter that learned ``prompt`` (``models.adapter_file_for``), so a run on a
    ``adapter-<style>`` prompt keeps the rules-taught adapter it was taught on."""
    if backend != "llama" or options.get("adapter") is not None or not _bundled(options.get("model")):
        return options
    file = adapter_file_for(prompt)
    shipped = default_adapter_path(file) if file != ADAPTER_FILE else None
    return {**options, "adapter": str(shipped)} if shipped is not None else options


# the flat keys of config.yml before the sections: key -> (section, key in the section)
_LEGACY = {"reward": ("reward", "name"), "weights": ("reward", "weights"),
           "objective": ("reward", "objective"), "proxy_weights": ("reward", "proxy_weights"),
           "backend": ("llm", "backend"), "prompt": ("llm", "prompt"), "scene": ("llm", "scene"),
           "backend_options": ("llm", "options"), "cache": ("llm", "cache"),
           "overlap": ("llm", "overlap")}
_SECTIONS = {"reward": RewardConfig, "llm": LLMConfig}


@dataclass
class TrainConfig:
    """Everything that defines a run; ``config.yml`` is ``to_dict()``."""

    env_id: str = "highway-fast-v0"  # highway-env id
    algo: str = "dqn"  # dqn | ppo
    timesteps: int = 20000  # environment steps to train for (over all envs)
    seed: int = 0
    n_envs: int = 1  # envs stepped together (SB3 DummyVecEnv); their LLM requests go out together
    env_config: dict[str, Any] = field(default_factory=dict)  # highway-env config overrides
    sim: str | None = None  # what trains: highway-env | envpool (EnvPool's C++ port); None:
    # fastsim.default_sim(env_id), EnvPool for the straight highway where it is installed
    eval_sim: str = "highway-env"  # what evaluates: highway-env, the reference, or envpool
    hyperparams: dict[str, Any] = field(default_factory=dict)  # overrides of configs/<algo>.yml
    reward: RewardConfig = field(default_factory=RewardConfig)
    llm: LLMConfig = field(default_factory=LLMConfig)
    checkpoint_every: int = 5000  # steps between checkpoints (0: none)
    save_replay_buffer: bool = True  # DQN: with the model and each checkpoint, for resume
    torch_threads: int = 1  # the MLPs are tiny: one thread leaves the other cores to env and LLM
    progress_bar: bool = True

    def __post_init__(self) -> None:
        if self.sim is None:
            self.sim = default_sim(self.env_id)

    @classmethod
    def nest(cls, data: dict[str, Any], where: str = "config") -> dict[str, Any]:
        """``data`` with the flat keys of older folders moved into their sections; unknown keys
        are an error. ``reward`` may be a bare name (``reward: combined``)."""
        if not isinstance(data, dict):
            raise RunError(f"{where}: expected a mapping of run settings")
        known = {f.name for f in fields(cls)}
        out: dict[str, Any] = {}
        legacy = False
        # ``resolved``: what a run folder's config.yml records of the values it used (read, not set)
        data = {k: v for k, v in data.items() if k != "resolved"}
        for key, value in copy.deepcopy(data).items():
            if key in _SECTIONS and isinstance(value, dict):
                out.setdefault(key, {}).update(value)
            elif key in _LEGACY:
                section, name = _LEGACY[key]
                out.setdefault(section, {})[name] = value
                legacy = True
            elif key in known:
                out[key] = value
            else:
                raise RunError(f"{where}: unknown setting {key!r}; known: "
                               f"{', '.join(sorted(known | set(_LEGACY)))}")
        llm = out.get("llm", {})
        if legacy and llm.get("backend", LLMConfig.backend) in LLM_BACKENDS:
            llm.setdefault("budget", 1.0)  # written before the reward student: every step asked
        if "student" in llm and llm["student"] is None:
            llm["student"] = SHIPPED  # written before a fresh student was the default
        if llm.get("prompt") is not None:
            llm["prompt"] = current_name(str(llm["prompt"]))  # a renamed variant: its new name
        if "cold" in llm:
            # written before the stand-in had its name: ``cold: rules`` was the prompt's twin,
            # paid under the budget with no waiting
            cold = llm.pop("cold")
            if cold not in LEGACY_COLD:
                raise RunError(f"{where}: unknown cold-start {cold!r}; use stand_in: "
                               f"{' | '.join(STAND_INS)}")
            llm.setdefault("stand_in", LEGACY_COLD[cold])
            llm.setdefault("pace", "budget")
            if llm.get("warmup_labels") is None:
                llm["warmup_labels"] = 0
        for name, section_cls in _SECTIONS.items():
            allowed = {f.name for f in fields(section_cls)}
            unknown = sorted(set(out.get(name, {})) - allowed)
            if unknown:
                raise RunError(f"{where}: unknown {name} setting {unknown[0]!r}; known: "
                               f"{', '.join(sorted(allowed))}")
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> TrainConfig:
        """A config from its mapping: nested sections, or the flat layout of older run folders."""
        nested = cls.nest(data, where)
        for name, section_cls in _SECTIONS.items():
            nested[name] = section_cls(**nested.get(name, {}))
        try:
            return cls(**nested)
        except TypeError as e:
            raise RunError(f"{where}: {e}") from None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @cached_property
    def template(self) -> PromptTemplate:
        """The prompt, loaded once per config."""
        return PromptTemplate.load(self.llm.prompt, self.llm.scene)

    def validate(self) -> None:
        """Every name resolves and the env can be made, before anything is written."""
        if self.algo not in ALGO_NAMES:
            raise RunError(f"unknown algo {self.algo!r}; choose one of {', '.join(ALGO_NAMES)}")
        if self.llm.backend not in BACKENDS:
            raise RunError(f"unknown backend {self.llm.backend!r}; choose one of {', '.join(BACKENDS)}")
        if self.reward.name not in REWARDS:
            raise RunError(f"unknown reward {self.reward.name!r}; choose one of {', '.join(REWARDS)}")
        if self.timesteps <= 0:
            raise RunError(f"--timesteps must be a positive number of steps, got {self.timesteps}")
        if self.seed < 0:
            raise RunError(f"--seed must be >= 0, got {self.seed}")
        if isinstance(self.n_envs, bool) or not isinstance(self.n_envs, int) or self.n_envs < 1:
            raise RunError(f"--n-envs must be a whole number of envs, at least 1, got {self.n_envs!r}")
        if self.checkpoint_every < 0 or self.torch_threads < 0:
            raise RunError("--checkpoint-every and torch_threads must be >= 0, got "
                           f"{self.checkpoint_every} and {self.torch_threads}")
        for section, weights in (("--a/--b/--c", self.reward.weights),
                                 ("proxy weights", self.reward.proxy_weights)):
            bad = {k: v for k, v in weights.items()
                   if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)}
            if bad:
                k = next(iter(bad))
                raise RunError(f"{section}: {k} must be a finite number, got {bad[k]!r}")
        other = sorted(set(self.reward.weights) - set(WEIGHTED["env-llm"]))
        if self.reward.name == "env-llm" and other:
            raise RunError(f"--{other[0]} weighs the combined reward; env-llm takes --c only "
                           "(the cost of a step off the LLM's answer)")
        spec = self.reward.spec
        if spec.needs_llm and self.llm.backend == NONE:
            raise RunError(f"--reward {spec.name} needs an LLM: pass --backend rules, llama or openai")
        llm = self.llm
        if llm.budget is not None and not 0.0 < llm.budget <= 1.0:
            raise RunError(f"--llm-budget is a share of steps in (0, 1], got {llm.budget}; "
                           "1.0 asks the LLM every step")
        if not 0.0 <= llm.audit <= 1.0:
            raise RunError(f"the audit share must be in [0, 1], got {llm.audit}")
        if llm.amortized(spec):
            check_audit_share(llm.share, llm.audit)
        if llm.warmup_labels is not None and (isinstance(llm.warmup_labels, bool) or not
                                              isinstance(llm.warmup_labels, int)
                                              or llm.warmup_labels < 0):
            raise RunError(f"--warmup-labels must be a whole number >= 0, got {llm.warmup_labels!r}")
        check_stand_in(llm.stand_in)
        check_pace(llm.pace)
        if isinstance(llm.parallel, bool) or not isinstance(llm.parallel, int) or llm.parallel < 1:
            raise RunError(f"--llm-parallel must be a whole number of requests >= 1, got "
                           f"{llm.parallel!r}")
        amortized = llm.amortized(spec)
        if llm.stand_in != "none" and not amortized:
            every = " under --llm-budget 1" if llm.backend in LLM_BACKENDS else ""
            raise RunError(f"--stand-in {llm.stand_in} pays for a model's reward student; the "
                           f"{llm.backend} backend{every} answers every step itself: drop "
                           "--stand-in")
        if llm.warmup_labels and not amortized:
            raise RunError(f"--warmup-labels fits a model's reward student; the {llm.backend} "
                           "backend answers every step itself: drop --warmup-labels")
        if amortized and llm.pace == "budget" and llm.warmup_labels:
            allowed = int(llm.share * self.timesteps)
            if llm.warmup_labels > allowed:
                raise RunError(f"--warmup-labels {llm.warmup_labels} is more than --llm-budget "
                               f"{llm.share} allows over {self.timesteps} steps ({allowed} calls) "
                               "under --llm-pace budget; lower it, raise the budget or use "
                               "--llm-pace faithful")
        if llm.student_folder is not None and not (llm.student_folder / STUDENT_FILE).is_file():
            raise RunError(f"--reward-student {llm.student}: no {STUDENT_FILE} there; give a run "
                           "folder trained with a reward student")
        if spec.per == "episode":
            Objective.load(self.reward.objective)
            proxy_weights(self.reward.proxy_weights)
            check_credit(self.reward.credit)
        check_hyperparams(self.hyperparams)  # the user's own values, named as given
        check_hyperparams(run_hyperparams(self.algo, self.env_id, self.hyperparams,
                                          spec.per == "episode"), algo=self.algo, n_envs=self.n_envs)
        self.template  # noqa: B018  (loads and checks the prompt files)
        check_sim(self.sim)
        check_sim(self.eval_sim, "--eval-sim")
        for sim in dict.fromkeys((self.sim, self.eval_sim)):
            # every setting checked first (env_settings.check_settings), then the env made once
            make_raw_env(self.env_id, self.env_config, sim=sim).close()
