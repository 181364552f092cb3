"""The user's objective for the episode judge: rho1 (task), rho2 (objective with examples), rho4
(question), from ``prompts/proxy/<objective>/``, and the thresholds of its rules judge (``rule.yml``).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from offline_llmrl.decision import check_grammar
from offline_llmrl.paths import data_dir
from offline_llmrl.prompts import PromptError
from offline_llmrl.rewards.episode import Episode
from offline_llmrl.rewards.episode_text import (
    describe_episode,
    describe_episode_compact,
    describe_episode_marked,
)

OBJECTIVE_FILES = ("task", "objective", "question")
GRAMMAR_FILE = "yes_no.gbnf"
# rho3: the paper's timeline; the short one; the short one with each sum set against its limit
EPISODE_FORMATS = ("timeline", "compact", "marked")
ADAPTER_PREFIX = "adapter-"  # prompts/proxy/adapter-<objective>: what the bundled judge learned
# old objective names, still read (with a DeprecationWarning) until the next release
RENAMED_OBJECTIVES = {f"student-{o}": f"{ADAPTER_PREFIX}{o}" for o in ("conservative", "aggressive")}


class ProxyError(PromptError):
    """An objective folder or proxy setting that cannot be used; one line naming the file."""


@dataclass(frozen=True)
class RuleThresholds:
    """The rules judge says Yes only when every one of these holds (``rule.yml``)."""

    allow_collision: bool = False
    min_headway_s: float = 1.0  # time headway to the car ahead [s]
    max_close_steps: int = 2  # longest run of consecutive steps under min_headway_s
    max_lane_changes_per_min: float = 4.0
    min_mean_speed_mph: float = 0.0

    @classmethod
    def from_yaml(cls, path: Path) -> RuleThresholds:
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            raise ProxyError(f"{path}:{mark.line + 1 if mark else 1}: not valid YAML") from None
        if not isinstance(data, dict):
            raise ProxyError(f"{path}:1: expected a mapping of rule thresholds")
        known = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ProxyError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join(known)})")
        out: dict[str, Any] = {}
        for key, value in data.items():
            kind = bool if key == "allow_collision" else int if key == "max_close_steps" else float
            if kind is bool and not isinstance(value, bool):
                raise ProxyError(f"{path}: {key} must be true or false, got {value!r}")
            try:
                out[key] = kind(value)
            except (TypeError, ValueError):
                raise ProxyError(f"{path}: {key} must be a number, got {value!r}") from None
        return cls(**out)


def objectives() -> list[str]:
    root = data_dir("prompts") / "proxy"
    return sorted(p.name for p in root.iterdir() if p.is_dir() and p.name not in RENAMED_OBJECTIVES
                  ) if root.is_dir() else []


@dataclass(frozen=True)
class Objective:
    """rho1 (task), rho2 (objective with examples), rho4 (question), and the rule thresholds."""

    name: str
    task: str
    objective: str
    question: str
    rule: RuleThresholds | None  # None: the folder has no rule.yml

    episode_format: str = "timeline"  # how rho3 is written (objective.yml ``episode:``)

    @classmethod
    def load(cls, name_or_dir: str | Path = "conservative") -> Objective:
        """A named objective under ``prompts/proxy/``, or a folder with the same files.

        An optional ``objective.yml`` names the rho3 format (``episode: timeline | compact``) and
        another objective (``extends: NAME``) whose files fill in the ones this folder lacks.
        """
        path = _objective_dir(name_or_dir)
        meta = _read_meta(path)
        parent = meta.get("extends")
        if parent is not None:
            if str(parent) == path.name:
                raise ProxyError(f"{path / 'objective.yml'}: extends itself")
            base_dir = _objective_dir(parent)
        parts = {}
        for part in OBJECTIVE_FILES:
            f = path / f"{part}.txt"
            if not f.exists() and parent is not None:
                f = base_dir / f"{part}.txt"
            if not f.exists():
                raise ProxyError(f"{f}: missing; an objective folder needs "
                                 f"{', '.join(p + '.txt' for p in OBJECTIVE_FILES)}")
            text = f.read_text(encoding="utf-8").strip()
            if not text:
                raise ProxyError(f"{f}:1: empty prompt file")
            parts[part] = text
        rule_file = path / "rule.yml"
        if not rule_file.exists() and parent is not None:
            rule_file = base_dir / "rule.yml"
        rule = RuleThresholds.from_yaml(rule_file) if rule_file.exists() else None
        if rule is not None:  # {min_headway_s} and the like: the thresholds, never a copy
            parts = {k: _fill(v, rule) for k, v in parts.items()}
        fmt = str(meta.get("episode", "timeline"))
        if fmt not in EPISODE_FORMATS:
            raise ProxyError(f"{path / 'objective.yml'}: episode must be one of "
                             f"{', '.join(EPISODE_FORMATS)}, got {fmt!r}")
        return cls(name=path.name, rule=rule, episode_format=fmt, **parts)

    def adapter(self) -> Objective:
        """The shipped ``adapter-<name>`` version of this objective (the compact one the judge
        adapter learned), else this one itself."""
        name = ADAPTER_PREFIX + self.name
        return self if self.name.startswith(ADAPTER_PREFIX) or name not in objectives() \
            else Objective.load(name)

    def student(self) -> Objective:
        """``adapter()``, by its old name, until the next release."""
        warnings.warn("Objective.student() is now Objective.adapter(); student() is read as "
                      "adapter() until the next release", DeprecationWarning, stacklevel=2)
        return self.adapter()

    def episode_text(self, episode: Episode) -> str:
        """rho3 in this objective's format; ``compact`` counts close steps at its own headway."""
        rule = self.rule or RuleThresholds()
        if self.episode_format == "compact":
            return describe_episode_compact(episode, rule.min_headway_s)
        if self.episode_format == "marked":
            return describe_episode_marked(episode, **{f.name: getattr(rule, f.name)
                                                       for f in fields(rule)})
        return describe_episode(episode)

    def messages(self, episode_text: str) -> list[dict[str, str]]:
        """The chat: fixed rho1 + rho2 first, so a local model reuses its KV cache across calls."""
        return [{"role": "system", "content": f"{self.task}\n\n{self.objective}"},
                {"role": "user", "content": f"{episode_text}\n\n{self.question}"}]


def _fill(text: str, rule: RuleThresholds) -> str:
    values = {f.name: getattr(rule, f.name) for f in fields(rule)}
    return re.sub(r"\{(\w+)\}", lambda m: f"{values[m.group(1)]:g}" if m.group(1) in values
                  and not isinstance(values[m.group(1)], bool) else m.group(0), text)


def _objective_dir(name_or_dir: str | Path) -> Path:
    path = Path(name_or_dir)
    if path.is_dir():
        return path
    new = RENAMED_OBJECTIVES.get(str(name_or_dir))
    if new is not None:
        warnings.warn(f"the objective {str(name_or_dir)!r} is now called {new!r}; "
                      f"{str(name_or_dir)!r} is read as {new!r} until the next release",
                      DeprecationWarning, stacklevel=3)
        name_or_dir = new
    if str(name_or_dir) not in objectives():
        raise ProxyError(f"unknown objective {str(name_or_dir)!r}; choose one of "
                         f"{', '.join(objectives())} or give a folder")
    return data_dir("prompts") / "proxy" / str(name_or_dir)


def _read_meta(path: Path) -> dict[str, Any]:
    f = path / "objective.yml"
    if not f.exists():
        return {}
    try:
        data = yaml.safe_load(f.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError:
        raise ProxyError(f"{f}:1: not valid YAML") from None
    unknown = sorted(set(data) - {"extends", "episode"}) if isinstance(data, dict) else ["?"]
    if unknown:
        raise ProxyError(f"{f}: unknown key {unknown[0]!r} (known: extends, episode)")
    return data


def read_yes_no_grammar(folder: Path | None = None) -> str:
    path = (folder or data_dir("grammars")) / GRAMMAR_FILE
    text = path.read_text(encoding="utf-8")
    check_grammar(text, path)
    return text
