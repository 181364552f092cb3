"""SB3 training runs: a run folder with the model, its exact config, logs and checkpoints.

The run's env, backend and reward student come from ``offline_llmrl.build``; this module holds
the SB3 run and its callbacks (checkpoints, episode rows, late rewards, the progress line).
"""

from __future__ import annotations

import contextlib
import csv
import difflib
import inspect
import json
import math
import shutil
import signal
import sys
import threading
import time
import warnings
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from offline_llmrl.build import build_backend, build_env, build_labeller, shaped_envs
from offline_llmrl.cache import unwrap
from offline_llmrl.config import RunError, TrainConfig
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.hyperparams import check_hyperparams, check_learning_starts
from offline_llmrl.paths import data_dir
from offline_llmrl.rewards.amortized import AmortizedLabeller
from offline_llmrl.rewards.episode import SOURCES
from offline_llmrl.rewards.proxy import ProxyRewardWrapper
from offline_llmrl.rewards.settings import WARN_AGREEMENT, WARN_STAND_IN
from offline_llmrl.rewards.shaping import LLMRewardWrapper
from offline_llmrl.rewards.step import WEIGHTED, default_weights
from offline_llmrl.runs import ALGOS, RunFolder, load_algo

CSV_FIELDS = ("episode", "timesteps", "env_return", "shaped_return", "length", "llm_agreement",
              "llm_invalid", "lane_changes", "mean_speed", "collision", "llm_calls", "from_llm",
              "from_cache", "from_student", "from_stand_in", "from_none", "wall_s")


def hyperparams(algo: str, env_id: str, overrides: dict[str, Any] | None = None,
                per_episode: bool = False) -> dict[str, Any]:
    """``configs/<algo>.yml`` for ``env_id`` (and its ``proxy`` entry for a per-episode
    reward) with ``overrides``; a key SB3 does not take is an error naming the closest one."""
    table = yaml.safe_load((data_dir("configs") / f"{algo}.yml").read_text())
    hp = dict(table.get("default", {}))
    hp.update(table.get(env_id) or {})
    if per_episode:
        hp.update(table.get("proxy") or {})
    hp.update(overrides or {})
    takes = set(inspect.signature(ALGOS[algo].__init__).parameters) - {"self", "env", "seed",
                                                                        "tensorboard_log", "verbose"}
    for key in hp:
        if key not in takes:
            near = difflib.get_close_matches(key, sorted(takes), n=1)
            raise RunError(f"--hyperparams: {algo.upper()} takes no {key!r}"
                           + (f"; did you mean {near[0]!r}?" if near else ""))
    return check_hyperparams(hp)


@contextlib.contextmanager
def _interrupts_held():
    """Ctrl-C and SIGTERM held until the block ends, then delivered.

    One that lands inside a save interrupts torch's zip writer half-way, whose own error on
    closing then replaces the interrupt: the run exited 1, not 130 or 143, and left no model.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _frame: pending.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


def _save_atomic(save: Callable[[Path], None], path: Path) -> None:
    """Write through a temporary file, so a kill mid-save never leaves a truncated file; an
    interrupt waits for the save to finish."""
    tmp = path.with_name(path.name + ".tmp")
    with _interrupts_held():
        save(tmp)
        tmp.replace(path)


class Checkpoints(BaseCallback):
    """Every ``every`` steps: the model, DQN's replay buffer and the episode count, atomically.

    ``checkpoints/model_<steps>_steps.zip`` is written last, so it marks a complete checkpoint.
    """

    def __init__(self, run: RunFolder, every: int, log: EpisodeLog, replay: bool,
                 labels: Callable[[Path, Path], None] | None = None) -> None:
        super().__init__()
        self.run, self.every, self.log, self.replay = run, every, log, replay
        self.labels = labels  # saves the reward student and its counters, if the run has one

    def _on_step(self) -> bool:
        # a vectorized run steps n envs per call: save when a multiple of ``every`` is crossed
        n_envs = getattr(self.training_env, "num_envs", 1)
        if self.num_timesteps // self.every > (self.num_timesteps - n_envs) // self.every:
            self.run.checkpoints.mkdir(parents=True, exist_ok=True)
            n = self.num_timesteps
            if self.replay and getattr(self.model, "replay_buffer", None) is not None:
                _save_atomic(self.model.save_replay_buffer, self.run.checkpoint_buffer(n))
            if self.labels is not None:
                self.labels(self.run.checkpoint_student(n), self.run.checkpoint_labels(n))
            self.run.checkpoint_meta(n).write_text(json.dumps({"timesteps": n,
                                                               "episodes": self.log.episodes}))
            _save_atomic(self.model.save, self.run.checkpoint_model(n))
        return True


class DeferredRolloutBuffer(RolloutBuffer):
    """PPO's rollout buffer, whose rewards are made final before returns and advantages.

    ``DeferredLabels`` installs it on the model's own buffer when training starts (``install``),
    so a PPO of your own needs no ``rollout_buffer_class``; passing it as PPO's
    ``rollout_buffer_class`` does the same.
    """

    before_returns: Callable[[], None] | None = None

    def compute_returns_and_advantage(self, last_values: Any, dones: Any) -> None:
        if self.before_returns is not None:
            self.before_returns()
        super().compute_returns_and_advantage(last_values, dones)

    @classmethod
    def install(cls, buffer: RolloutBuffer) -> None:
        """Give ``buffer`` (SB3's ``RolloutBuffer`` or a subclass of it, such as
        ``DictRolloutBuffer``) this hook in place: it adds a method and no state."""
        if isinstance(buffer, cls):
            return
        kind = type(buffer)
        buffer.__class__ = cls if kind is RolloutBuffer else type(
            f"Deferred{kind.__name__}", (cls, kind), {"__doc__": cls.__doc__})


class DeferredLabels(BaseCallback):
    """The SB3 callback that adds what a late LLM answer (or an episode verdict) changes to the
    stored transition of its step, for DQN and PPO, one env or several.

    ``envs``: the shaping wrappers (``LLMRewardWrapper``, ``ProxyRewardWrapper``), env ``i``
    filling column ``i`` of the buffer; an env that holds one further in (under wrappers of
    your own) or a vectorized env of them is looked into. Left out, they are found in the
    model's own ``training_env`` when training starts (a ``DummyVecEnv``, EnvPool's
    ``BatchedVecEnv``, under SB3's ``VecEnvWrapper``s). Each step's id is the wrapper's ``t``
    after the step.

    A correction is added, never put in place: PPO's stored reward of a truncated step also holds
    SB3's ``gamma * V(s_T)``. DQN: into the replay buffer, while the transition is still there.
    PPO: into the rollout buffer; at the rollout's end it waits for the answers still out, so
    every reward of the rollout is final before SB3 computes its advantages (it gives the
    model's rollout buffer that hook itself: ``DeferredRolloutBuffer.install``).

    Every correction lands in one count: ``applied``, ``expired`` (its transition was gone) or
    ``unused`` (it came after training stopped and no buffer that is learned from again holds
    its step). At the end of ``learn`` it waits for the answers still out (DQN's replay buffer
    takes them) and warns in one line (a ``UserWarning``) when some changed nothing.
    """

    def __init__(self, envs: Any = None) -> None:
        super().__init__()
        self._given = envs is not None
        self.envs: list[LLMRewardWrapper | ProxyRewardWrapper] = (
            self.find_wrappers(envs) if envs is not None else [])  # env i fills column i
        self.where: dict[tuple[int, int], int] = {}  # (env, step id) -> buffer position
        self.newest = [0] * len(self.envs)  # the last step id stored, per env
        self.applied = self.expired = self.unused = 0

    @staticmethod
    def find_wrappers(envs: Any) -> list[LLMRewardWrapper | ProxyRewardWrapper]:
        """The shaping wrappers of ``envs`` in env order: a list of envs or one env, each
        a shaping wrapper, a gym env wrapping one, or a vectorized env (under its wrappers)
        whose envs are in this process."""
        out: list[LLMRewardWrapper | ProxyRewardWrapper] = []
        for env in envs if isinstance(envs, (list, tuple)) else [envs]:
            venv = env
            while isinstance(venv, VecEnvWrapper):
                venv = venv.venv
            if isinstance(venv, VecEnv):
                if not isinstance(venv, DummyVecEnv):
                    raise OfflineLLMRLError(
                        f"DeferredLabels: the envs of a {type(venv).__name__} run in other "
                        "processes, where their late answers cannot reach the buffer; step "
                        "them in this one (DummyVecEnv, or make_env's settings={'n_envs': N})")
                out += DeferredLabels.find_wrappers(list(venv.envs))
                continue
            inner = env
            while not isinstance(inner, (LLMRewardWrapper, ProxyRewardWrapper)):
                if not isinstance(inner, gym.Wrapper):
                    raise OfflineLLMRLError(
                        f"DeferredLabels: {type(env).__name__} holds no shaping wrapper "
                        "(LLMRewardWrapper or ProxyRewardWrapper); train on "
                        "offline_llmrl.make_env's env, under wrappers of your own if you like")
                inner = inner.env
            out.append(inner)
        return out

    def _init_callback(self) -> None:
        n_envs = self.training_env.num_envs
        if not self._given:
            self.envs = self.find_wrappers(self.training_env)
        if len(self.envs) != n_envs:
            raise OfflineLLMRLError(
                f"DeferredLabels: {len(self.envs)} shaping wrappers for the model's {n_envs} "
                "envs; pass the env the model trains on, or nothing (DeferredLabels() finds "
                "them in the model's env)")
        if len(self.newest) != n_envs:
            self.newest = [0] * n_envs
        buffer = getattr(self.model, "rollout_buffer", None)
        if isinstance(buffer, RolloutBuffer):
            DeferredRolloutBuffer.install(buffer)
            buffer.before_returns = self.finish_rollout
        replay = getattr(self.model, "replay_buffer", None)
        for env in self.envs:
            if replay is not None and hasattr(env, "horizon"):
                env.horizon = replay.buffer_size  # later than this, the transition is gone
        self._start = self.counters()

    def _buffer(self) -> Any:
        replay = getattr(self.model, "replay_buffer", None)
        return self.model.rollout_buffer if replay is None else replay

    def _on_rollout_start(self) -> None:
        if isinstance(self._buffer(), RolloutBuffer):
            self.where.clear()  # a new rollout overwrites the old positions

    def _on_step(self) -> bool:
        buffer = self._buffer()
        for i, env in enumerate(self.envs):  # SB3 stores this step's transition at buffer.pos next
            self.newest[i] = env.t
            self.where[(i, env.t)] = buffer.pos
        self._apply(buffer)
        return True

    def _apply(self, buffer: Any) -> None:
        size = buffer.buffer_size  # positions per env column
        for i, env in enumerate(self.envs):
            for step, delta in env.take_corrections():
                pos = self.where.get((i, step))
                if pos is None or self.newest[i] - step >= size:
                    self.expired += 1  # overwritten (or from a rollout already learned from)
                    continue
                buffer.rewards[pos, i] += delta
                self.applied += 1
        if len(self.where) > 2 * size * len(self.envs):
            self.where = {(i, k): v for (i, k), v in self.where.items()
                          if self.newest[i] - k < size}

    def finish_rollout(self) -> None:
        for env in self.envs:
            env.collect_late(block=True)
        self._apply(self.model.rollout_buffer)

    def _settle(self) -> None:
        """Waits for the answers still out. DQN's replay buffer takes them (it is saved and a
        resumed run learns from it); PPO's last rollout was learned from, so there they are
        unused. The rows of the episodes they complete stay with the envs (``finish``)."""
        for env in self.envs:
            env.collect_late(block=True)
        replay = getattr(self.model, "replay_buffer", None)
        if replay is not None:
            self._apply(replay)
        else:
            for env in self.envs:
                self.unused += len(env.take_corrections())

    def _on_training_end(self) -> None:
        self._settle()
        now, start = self.counters(), getattr(self, "_start", {})
        got = {k: now[k] - start.get(k, 0) for k in now}
        lost = got["deferred_expired"] + got["deferred_unused"]
        if lost:
            warnings.warn(
                f"DeferredLabels: {lost} of {sum(got.values())} late answers changed no stored "
                f"reward ({got['deferred_expired']} expired: their transitions had left the "
                f"buffer; {got['deferred_unused']} unused: they came after the last update); "
                f"{got['deferred_applied']} applied", stacklevel=2)

    def finish(self) -> list[dict[str, Any]]:
        """After training: waits for the answers still out (as the end of ``learn`` does) and
        returns the rows of the episodes they complete."""
        self._settle()
        return [r for env in self.envs for r in env.finish()]

    def counters(self) -> dict[str, int]:
        """Where every late answer went: ``deferred_applied``, ``deferred_expired`` (its
        transition had left the buffer, here or in the env) and ``deferred_unused``."""
        expired = self.expired + sum(getattr(env, "expired", 0) for env in self.envs)
        return {"deferred_applied": self.applied, "deferred_expired": expired,
                "deferred_unused": self.unused}

    def restore(self, counters: dict[str, Any]) -> None:
        self.applied = int(counters.get("deferred_applied", 0))
        self.expired = int(counters.get("deferred_expired", 0))
        self.unused = int(counters.get("deferred_unused", 0))


class LabelProgress(BaseCallback):
    """The LLM's share of steps and the audit agreement beside the progress bar."""

    def __init__(self, labeller: AmortizedLabeller, bar: ProgressBarCallback | None,
                 every: int = 100) -> None:
        super().__init__()
        self.labeller, self.bar, self.every = labeller, bar, every

    def _on_step(self) -> bool:
        if self.bar is not None and self.n_calls % self.every == 0:
            lab = self.labeller
            audit = lab.audit_agreement
            state = "waiting for the model" if lab.waits else "student faithful"
            self.bar.pbar.set_description_str(
                f"{state}; LLM {lab.calls / max(lab.steps, 1):.1%}, audit "
                f"{'-' if audit is None else f'{audit:.2f}'} ({lab.audits})", refresh=False)
        return True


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
            for st in info.get("late_episode_stats", ()):
                self.write(st)
            st = info.get("episode_stats")
            if st is not None:
                self.write(st)
        return True

    def write(self, st: dict[str, Any]) -> None:
        """One finished episode's row (a proxy episode's once its verdict is in)."""
        self.episodes += 1
        row = {"episode": self.episodes, "timesteps": self.num_timesteps,
               "wall_s": round(time.perf_counter() - self.t0, 3), **st}
        self._w.writerow({k: row.get(k) for k in CSV_FIELDS})
        self._fh.flush()
        if self.logger is not None:
            self.logger.record("episode/env_return", st["env_return"])
            self.logger.record("episode/shaped_return", st["shaped_return"])
            if not math.isnan(st["llm_agreement"]):
                self.logger.record("episode/llm_agreement", st["llm_agreement"])

    def close(self) -> None:
        self._fh.close()


def _restore(run: RunFolder) -> str | None:
    """A run killed before it saved ``model.zip``: its newest complete checkpoint becomes the
    model, and ``episodes.csv`` is cut back to that checkpoint. Returns what was done."""
    if run.model_file.is_file():
        return None
    steps = run.newest_checkpoint()
    if steps is None:
        return None
    shutil.copyfile(run.checkpoint_model(steps), run.model_file)
    for src, dst in ((run.checkpoint_buffer(steps), run.replay_buffer_file),
                     (run.checkpoint_student(steps), run.student_file),
                     (run.checkpoint_labels(steps), run.labels_file)):
        if src.is_file():
            shutil.copyfile(src, dst)
    meta = json.loads(run.checkpoint_meta(steps).read_text())
    if run.episodes_file.is_file():
        lines = run.episodes_file.read_text().splitlines(keepends=True)
        run.episodes_file.write_text("".join(lines[:1 + int(meta["episodes"])]))
    return f"resuming from the checkpoint at step {steps} (model.zip was missing)"


def resolved(cfg: TrainConfig, hp: dict[str, Any], backend: Any,
             labeller: AmortizedLabeller | None) -> dict[str, Any]:
    """What the run used where ``config.yml``'s settings leave it to a default: the SB3
    hyperparameters (``configs/<algo>.yml`` with the overrides), the LLM budget, the model (by
    content: its ``model_id`` names each file with its hash) and the reward student's start."""
    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if v is None or isinstance(v, (bool, int, float, str)):
            return v
        return getattr(v, "__name__", str(v))
    out: dict[str, Any] = {"hyperparams": plain(hp)}
    if backend is not None:
        inner = unwrap(backend)
        out["model_id"] = getattr(backend, "model_id", None)
        path = getattr(inner, "model_path", None) or cfg.llm.options.get("model")
        if path is not None:
            out["model_file"] = str(path)
        out["budget"] = cfg.llm.share
    if labeller is not None:
        out.update(student_start=labeller.origin, stand_in=labeller.stand_in_name,
                   pace=labeller.pace, parallel=labeller.parallel,
                   warmup_labels=labeller.warmup.get("labels", 0),
                   faithful_at_start=bool(labeller.warmup.get("faithful", labeller.trusted)))
    return out


def paid_by(envs: list[Any], cfg: TrainConfig, labeller: AmortizedLabeller | None
            ) -> dict[str, Any]:
    """Who paid the LLM term of the run's steps, as shares (``episode.SOURCES``: the model, the
    cache of its answers, its reward student, a stand-in, nothing), with the stand-in's name and
    the student's warm audit agreement and its 95 % interval. A resumed run's counts are the
    labeller's, which carry over; without a labeller, the steps of this process."""
    counts: Counter[str] = Counter()
    if labeller is not None:
        counts.update(labeller.sources)
    else:
        for env in envs:
            counts.update(getattr(env, "paid", {}))
    steps = sum(counts[s] for s in SOURCES)
    out: dict[str, Any] = {"backend": cfg.llm.backend, "steps": steps,
                           "stand_in_name": cfg.llm.stand_in}
    for s in SOURCES:
        out[s if s != "llm" else "model"] = round(counts[s] / steps, 4) if steps else None
    if labeller is not None:
        lab = labeller.summary()
        out.update(audits=lab["warm_audits"], audit_agreement=lab["warm_audit_agreement"],
                   audit_ci95=lab["warm_audit_ci95"], pace=cfg.llm.pace,
                   faithful_at_end=lab["faithful"], waited_steps=lab["waited_steps"],
                   warmup_labels=lab.get("warmup_labels", 0),
                   warmup_agreement=lab.get("warmup_held_out_agreement"))
    return out


def provenance_lines(summary: dict[str, Any]) -> list[str]:
    """What ``train`` prints last: who paid the reward, and a one-line warning each where a
    stand-in paid more than ``WARN_STAND_IN`` of the steps or the warm audits agreed less than
    ``WARN_AGREEMENT``."""
    paid = summary.get("paid_by")
    if not paid or not paid.get("steps"):
        return []

    def pct(key: str) -> str:
        v = paid.get(key)
        return "-" if v is None else f"{100 * v:.1f} %"
    name = paid["backend"]
    line = (f"reward paid by: {name} {pct('model')}, cache {pct('cache')}, reward student "
            f"{pct('student')}, stand-in ({paid['stand_in_name']}) {pct('stand_in')}, "
            f"nothing {pct('none')} of {paid['steps']} steps")
    if paid.get("audits"):
        lo, hi = paid["audit_ci95"]
        line += (f"; student audits {paid['audit_agreement']:.3f} [{lo:.3f}, {hi:.3f}] "
                 f"({paid['audits']})")
    lines = [line]
    if (paid.get("stand_in") or 0) > WARN_STAND_IN:
        lines.append(f"warning: the stand-in ({paid['stand_in_name']}) paid "
                     f"{pct('stand_in')} of the steps, not {name}; --stand-in none keeps the "
                     "reward the model's")
    agreement = paid.get("audit_agreement")
    if agreement is not None and agreement < WARN_AGREEMENT:
        lines.append(f"warning: the reward student agreed with {name} on {agreement:.1%} of its "
                     f"audits (under {WARN_AGREEMENT:.0%}); more --warmup-labels or --llm-pace "
                     "faithful keep its reward closer to the model's")
    return lines


def train(cfg: TrainConfig, out: Path, resume: bool = False,
          argv: list[str] | None = None, log_line: Callable[[str], None] | None = None
          ) -> dict[str, Any]:
    """Train (or continue) a run in ``out``; Ctrl-C saves what it has.

    Nothing is written before the backend, env and model exist; a folder left by a start that
    failed (no model, no checkpoint) is used as if it were empty.
    """
    run = RunFolder(Path(out))
    if resume:
        if not run.is_run(allow_checkpoint=True):
            raise RunError(f"{run.path} is not a run folder (no config.yml and model.zip or a "
                           "checkpoint) to resume")
    elif run.holds_other_files():
        raise RunError(f"{run.path} already holds files; pick a new --out or pass --resume {run.path}")
    cfg.validate()
    hp = hyperparams(cfg.algo, cfg.env_id, cfg.hyperparams, cfg.reward.spec.per == "episode")
    if not resume:  # a resumed DQN has learned already: its new --timesteps are a stretch
        check_learning_starts(hp, cfg.timesteps)
    if cfg.torch_threads > 0:
        import torch

        torch.set_num_threads(cfg.torch_threads)
    # the proxy reward builds its own episode judge; no per-step backend
    backend = None if cfg.reward.spec.per == "episode" else build_backend(cfg)
    if resume:
        note = _restore(run)  # only copies files inside a folder that exists already
        if note and log_line is not None:
            log_line(note)
    own = run.student_file if resume and run.student_file.is_file() else None
    folder = cfg.llm.student_folder
    given = RunFolder(folder).student_file if folder is not None else None
    t_warm = time.perf_counter()
    labeller = build_labeller(cfg, backend, own or given, resumed=own is not None,
                              progress=cfg.progress_bar)
    warm_s = time.perf_counter() - t_warm
    counters = (json.loads(run.labels_file.read_text())
                if own is not None and run.labels_file.is_file() else {})
    if labeller is not None and counters:
        labeller.restore(counters)
    env = build_env(cfg, backend, labeller)
    algo = ALGOS[cfg.algo]
    # rewards written after their step: late LLM answers, or an episode's verdict
    proxy = cfg.reward.spec.per == "episode"
    deferred_buffer = (labeller is not None or proxy) and cfg.algo == "ppo"
    try:
        run.path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        env.close()
        raise RunError(f"cannot make the run folder {run.path}: {e.strerror}; "
                       "pick another --out") from None
    if resume:
        model = load_algo(cfg.algo, run.model_file, env=env, tensorboard_log=str(run.tb))
        if deferred_buffer:
            model.rollout_buffer.__class__ = DeferredRolloutBuffer  # adds a hook, no state
        if (cfg.save_replay_buffer and run.replay_buffer_file.is_file()
                and hasattr(model, "replay_buffer")):
            model.load_replay_buffer(run.replay_buffer_file)
    else:
        if deferred_buffer:
            hp["rollout_buffer_class"] = DeferredRolloutBuffer
        model = algo(env=env, seed=cfg.seed, tensorboard_log=str(run.tb), verbose=0, **hp)
        run.config_file.write_text(yaml.safe_dump(
            {**cfg.to_dict(), "resolved": resolved(cfg, hp, backend, labeller)}, sort_keys=False))
    with run.command_file.open("a") as fh:
        fh.write(" ".join(argv or sys.argv) + "\n")
    log = EpisodeLog(run.episodes_file)
    callbacks: list[BaseCallback] = [log]
    bar = ProgressBarCallback() if cfg.progress_bar else None
    deferred = DeferredLabels(shaped_envs(env)) if labeller is not None or proxy else None
    if deferred is not None:
        deferred.restore(counters)
        callbacks.append(deferred)

    def save_labels(student_file: Path, labels_file: Path) -> None:
        """The reward student and its counters, each written atomically."""
        assert labeller is not None and deferred is not None
        labeller.student.save(student_file)
        state = {**labeller.counters(), **deferred.counters()}
        _save_atomic(lambda tmp: tmp.write_text(json.dumps(state)), labels_file)
    if labeller is not None:
        callbacks.append(LabelProgress(labeller, bar))
    if bar is not None:
        callbacks.append(bar)
    if cfg.checkpoint_every > 0:
        callbacks.append(Checkpoints(run, cfg.checkpoint_every, log, cfg.save_replay_buffer,
                                     save_labels if labeller is not None else None))
    interrupted = False
    t0 = time.perf_counter()
    try:
        model.learn(cfg.timesteps, callback=CallbackList(callbacks), progress_bar=False,
                    reset_num_timesteps=not resume, tb_log_name=cfg.algo)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        # the answers and verdicts still out: into the replay buffer before it is saved, and the
        # rows of the episodes they complete
        for st in deferred.finish() if deferred is not None else ():
            log.write(st)
        log.close()
        _save_atomic(model.save, run.model_file)
        if cfg.save_replay_buffer and getattr(model, "replay_buffer", None) is not None:
            _save_atomic(model.save_replay_buffer, run.replay_buffer_file)
        env.close()
        if labeller is not None:
            save_labels(run.student_file, run.labels_file)
    summary = {
        "run": str(run.path),
        "timesteps": int(model.num_timesteps),
        "episodes": log.episodes,
        "wall_s": round(time.perf_counter() - t0, 2),
        "interrupted": interrupted,
        "sim": cfg.sim,  # what trained
        "eval_sim": cfg.eval_sim,  # what evaluates
    }
    if cfg.reward.name in WEIGHTED:  # the shipped defaults (configs/rewards.yml) under its own
        summary["reward_weights"] = default_weights(cfg.reward.weights, cfg.reward.name)
    summary.update(run.episodes_summary())
    if backend is not None and cfg.reward.spec.needs_llm:
        summary["paid_by"] = paid_by(shaped_envs(env), cfg, labeller)
    if labeller is not None:
        summary["reward_student"] = {**labeller.summary(), "warmup_total_s": round(warm_s, 2),
                                     **deferred.counters()}
    elif deferred is not None:
        summary["verdicts"] = deferred.counters()
    inner = unwrap(backend)
    stats = inner.summary() if callable(getattr(inner, "summary", None)) else (
        getattr(inner, "stats", None) or {})
    summary.update({f"llm_{k}": v for k, v in stats.items()})
    run.summary_file.write_text(json.dumps(summary, indent=2))
    return summary
