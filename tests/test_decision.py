"""Answer parsing and the GBNF grammar files."""

from __future__ import annotations

import json
import re

import pytest

from offline_llmrl.actions import ACTIONS
from offline_llmrl.decision import (
    GRAMMAR_FILES,
    Decision,
    ParseError,
    check_grammar,
    grammar_path,
    parse_answer,
    read_grammar,
    split_grammar,
)
from offline_llmrl.paths import data_dir


@pytest.mark.parametrize(("text", "mode", "expected"), [
    ('{"decision": "FASTER"}', "one", ("FASTER", None)),
    ('{"decision":"SLOWER"}', "one", ("SLOWER", None)),
    ('"decision": {"FASTER"}', "one", ("FASTER", None)),
    ('Final Answer: "decision": {"LANE_LEFT"}', "one", ("LANE_LEFT", None)),
    ('I could go FASTER or SLOWER.\nFinal Answer: "decision": {"LANE_RIGHT"}', "one",
     ("LANE_RIGHT", None)),
    ('{"decision1": "FASTER", "decision2": "IDLE"}', "two", ("FASTER", "IDLE")),
    ('{"decision2": "IDLE", "decision1": "LANE_LEFT"}', "two", ("LANE_LEFT", "IDLE")),
    ('{"decision1": "FASTER", "decision2": "IDLE"}', "one", ("FASTER", None)),
    ('"decision1": {"SLOWER"}, "decision2": {"LANE_RIGHT"}', "two", ("SLOWER", "LANE_RIGHT")),
    ("IDLE", "one", ("IDLE", None)),
    ("  LANE_LEFT.\n", "one", ("LANE_LEFT", None)),
    ("FASTER looks risky; I choose SLOWER", "one", ("SLOWER", None)),
    ("first FASTER, then IDLE", "two", ("FASTER", "IDLE")),
    ('{"decision": "MAYBE"} so IDLE', "one", ("IDLE", None)),
])
def test_parse_answer(text, mode, expected):
    assert parse_answer(text, mode) == expected


@pytest.mark.parametrize("text", [
    "", "I am not sure.", '{"decision": "MAYBE"}', "faster", "go left", "LANE_LEFTISH",
    '{"decision": ""}'])
def test_parse_answer_rejects_junk(text):
    with pytest.raises(ParseError):
        parse_answer(text)


def test_decision_to_dict():
    d = Decision(best="IDLE", second="FASTER", raw="x", latency_s=0.1234567)
    assert d.to_dict() == {"best": "IDLE", "second": "FASTER", "raw": "x", "scores": None,
                           "latency_s": 0.123457, "cached": False, "valid": True}


def _expand(grammar: str, action: str, rule: str = "root") -> str:
    """The string ``rule`` produces with ``action`` chosen (rules other than action are flat)."""
    rules = dict(re.findall(r"^(\w+)\s*::=\s*(.+)$", grammar, flags=re.M))
    out = []
    for lit, name in re.findall(r'"((?:\\.|[^"\\])*)"|(\w+)', rules[rule]):
        if not name:
            out.append(json.loads(f'"{lit}"'))
        else:
            out.append(action if name == "action" else _expand(grammar, action, name))
    return "".join(out)


@pytest.mark.parametrize("mode", sorted(GRAMMAR_FILES))
def test_shipped_grammars(mode):
    """Each grammar lints clean, offers exactly the five actions and yields parseable JSON."""
    path = grammar_path(mode)
    assert path.parent == data_dir("grammars")
    text = read_grammar(mode)
    check_grammar(text, path)
    alternatives = re.search(r"^action\s*::=\s*(.+)$", text, flags=re.M).group(1)
    assert sorted(re.findall(r'"(\w+)"', alternatives)) == sorted(ACTIONS)
    for action in ACTIONS:
        answer = _expand(text, action)
        data = json.loads(answer)
        assert action in data.values()
        best, second = parse_answer(answer, mode)
        assert best == action
        assert second == (action if mode == "two" else None)


@pytest.mark.parametrize("mode", sorted(GRAMMAR_FILES))
def test_split_grammar_prefill_and_narrowing(mode):
    """The pre-filled prefix plus the narrowed answer is what the full grammar produces."""
    text = read_grammar(mode)
    prefill, answer = split_grammar(text, "g.gbnf", ("IDLE", "SLOWER"))
    check_grammar(answer, "answer.gbnf")
    assert re.search(r"^action\s*::=\s*\"IDLE\" \| \"SLOWER\"\s*$", answer, flags=re.M)
    assert "FASTER" not in re.sub(r"#.*", "", answer)
    assert prefill + _expand(answer, "IDLE") == _expand(text, "IDLE")
    with pytest.raises(ValueError, match="g.gbnf:1:"):
        split_grammar('root ::= answer\nanswer ::= "x"\n', "g.gbnf")


def test_all_grammar_files_lint():
    files = sorted(data_dir("grammars").glob("*.gbnf"))
    assert {f.name for f in files} >= set(GRAMMAR_FILES.values())
    for f in files:
        check_grammar(f.read_text(), f)


GOOD = 'root ::= "{\\"decision\\": \\"" action "\\"}"\naction ::= "IDLE" | "FASTER"\n'


@pytest.mark.parametrize(("text", "line", "what"), [
    ('# comment\nroot ::= "{\\"decision\\": \\"" action "}\naction ::= "IDLE"\n', 2,
     "unbalanced quotes"),
    ('root ::= action\n\naction ::= "IDLE" | "FASTER\n', 3, "unbalanced quotes"),
    ('start ::= action\naction ::= "IDLE"\n', 1, "no 'root"),
    ('# root ::= action\naction ::= "IDLE"\n', 1, "no 'root"),
    ('root ::= act\n9act ::= "IDLE"\n', 2, "bad rule name"),
])
def test_broken_grammar_names_path_and_line(tmp_path, text, line, what):
    path = tmp_path / "decision_one.gbnf"
    path.write_text(text)
    with pytest.raises(ValueError) as e:
        read_grammar("one", tmp_path)
    assert str(e.value).startswith(f"{path}:{line}:")
    assert what in str(e.value)


def test_custom_grammar_folder(tmp_path):
    (tmp_path / "decision_one.gbnf").write_text(GOOD)
    assert read_grammar("one", tmp_path) == GOOD


def test_quote_in_character_class_is_valid():
    check_grammar('root ::= "\\"" [^"]* "\\""\n', "string.gbnf")
