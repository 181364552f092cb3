"""The ``Decision`` value, the request every backend reads, grammar files and the parser."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offline_llmrl.actions import ACTIONS
from offline_llmrl.paths import data_dir
from offline_llmrl.scene import Scene

GRAMMAR_FILES = {"one": "decision_one.gbnf", "two": "decision_two.gbnf"}


class ParseError(ValueError):
    """An answer that names no action."""


@dataclass
class DecisionRequest:
    """What a backend is asked: the rendered chat, the scene it came from, the answer shape."""

    messages: list[dict[str, str]]
    scene: Scene
    mode: str = "one"  # "one": best only; "two": best and second best
    variant: str = "paper"
    prefix_chars: int = 0  # length of the fixed part at the start of the system message
    last_action: str = "IDLE"  # what the prompt says the agent did last (another prompt can re-render)

    @property
    def allowed(self) -> tuple[str, ...]:
        return self.scene.available_actions

    def prompt_bytes(self) -> bytes:
        return json.dumps([self.mode, self.messages], ensure_ascii=False).encode()


@dataclass
class Decision:
    best: str
    second: str | None = None
    raw: str = ""
    scores: dict[str, float] | None = None
    latency_s: float = 0.0
    cached: bool = False
    valid: bool = True
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "best": self.best,
            "second": self.second,
            "raw": self.raw,
            "scores": self.scores,
            "latency_s": round(self.latency_s, 6),
            "cached": self.cached,
            "valid": self.valid,
            **({"reasoning": self.extra["reasoning"]} if self.extra.get("reasoning") else {}),
            **({"error": self.extra["error"]} if self.extra.get("error") else {}),
        }


def grammar_path(mode: str, folder: Path | None = None) -> Path:
    return (folder or data_dir("grammars")) / GRAMMAR_FILES[mode]


def read_grammar(mode: str, folder: Path | None = None) -> str:
    path = grammar_path(mode, folder)
    text = path.read_text()
    check_grammar(text, path)
    return text


def check_grammar(text: str, path: Path | str) -> None:
    """A cheap GBNF lint so a broken file is named with its line before llama.cpp sees it."""
    rules = set()
    for lineno, line in enumerate(text.splitlines(), 1):
        body = line.strip()
        if not body or body.startswith("#"):
            continue
        unescaped = re.sub(r"\[(?:[^\]\\]|\\.)*\]", "", re.sub(r"\\.", "", body))
        if unescaped.count('"') % 2:
            raise ValueError(f"{path}:{lineno}: unbalanced quotes")
        if "::=" in body:
            name = body.split("::=", 1)[0].strip()
            if not re.fullmatch(r"[a-zA-Z][a-zA-Z0-9_-]*", name):
                raise ValueError(f"{path}:{lineno}: bad rule name {name!r}")
            rules.add(name)
    if "root" not in rules:
        raise ValueError(f"{path}:1: no 'root ::= ...' rule")


_ROOT = re.compile(r'^root\s*::=\s*"((?:[^"\\]|\\.)*)"\s+answer\s*$', re.M)
_ACTION_RULE = re.compile(r"^action\s*::=.*$", re.M)


def narrow_grammar(text: str, allowed: tuple[str, ...] | None) -> str:
    """The grammar with its ``action`` rule limited to the scene's available actions."""
    if not allowed:
        return text
    return _ACTION_RULE.sub("action ::= " + " | ".join(f'"{a}"' for a in allowed), text)


def split_grammar(text: str, path: Path | str, allowed: tuple[str, ...] | None = None
                  ) -> tuple[str, str]:
    """``(prefill, grammar)``: the literal that ``root`` starts with, and a grammar whose root is
    ``answer``, with ``action`` narrowed to ``allowed``."""
    m = _ROOT.search(text)
    if m is None:
        raise ValueError(f'{path}:1: expected `root ::= "<literal prefix>" answer`')
    prefill = json.loads(f'"{m.group(1)}"')
    return prefill, narrow_grammar(_ROOT.sub("root ::= answer", text), allowed)


def answer_grammar(mode: str, allowed: tuple[str, ...] | None = None,
                   folder: Path | None = None) -> tuple[str, str]:
    """``(prefill, grammar)`` of the ``mode`` grammar file, narrowed to ``allowed``."""
    return split_grammar(read_grammar(mode, folder), grammar_path(mode, folder), allowed)


_JSON_KEY = re.compile(r'"decision(?P<n>[12]?)"\s*:\s*\{?\s*"?(?P<a>[A-Z_]+)"?\s*\}?')
_BARE = re.compile(r"\b(" + "|".join(ACTIONS) + r")\b")


def parse_answer(text: str, mode: str = "one") -> tuple[str, str | None]:
    """Read the decision(s) from an answer.

    Accepts strict JSON (``{"decision": "FASTER"}``), the paper's ``"decision": {"FASTER"}``,
    ``"decision1"/"decision2"``, and, failing those, the last bare action name in the text.
    """
    keyed: dict[str, str] = {}
    for m in _JSON_KEY.finditer(text):
        if m.group("a") in ACTIONS:
            keyed[m.group("n") or "1"] = m.group("a")
    if keyed:
        best = keyed.get("1") or next(iter(keyed.values()))
        second = keyed.get("2") if mode == "two" else None
        return best, second
    bare = _BARE.findall(text)
    if not bare:
        raise ParseError(f"no action name in answer: {text[:80]!r}")
    if mode == "two" and len(bare) >= 2:
        return bare[-2], bare[-1]
    return bare[-1], None
