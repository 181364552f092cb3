"""Names renamed for one meaning each, their old names still read for one release: the prompt
``default`` is now ``paper``, ``--config`` is now ``--env-config``; the shipped students keep
their identities; the help texts say what the code does."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import typer.main
from conftest import cli

from offline_llmrl.paths import data_dir
from offline_llmrl.prompts import PromptTemplate, paper_variant, variants
from offline_llmrl.rewards.amortized import prompt_digest
from offline_llmrl.rewards.student import shipped_student

NOTICE = ("the prompt variant 'default' is now called 'paper'; 'default' is read as 'paper' "
          "until the next release")


def test_the_papers_prompt_is_paper_and_default_reads_as_it(recwarn):
    assert "paper" in variants() and "default" not in variants()
    paper = PromptTemplate.load()
    assert (paper.name, paper.scene_format, paper.style) == ("paper", "paper", "default")
    assert not recwarn.list
    with pytest.deprecated_call(match=NOTICE) as seen:
        old = PromptTemplate.load("default")
    assert old == paper
    assert [str(w.message) for w in seen] == [NOTICE]  # one line
    assert seen[0].filename == __file__  # it names the caller's line


def test_a_variant_that_extends_default_reads_the_papers_prompt(tmp_path):
    (tmp_path / "variant.yml").write_text("extends: default\nstyle: conservative\n")
    (tmp_path / "rules.txt").write_text("Keep right.\n")
    with pytest.deprecated_call(match=NOTICE):
        t = PromptTemplate.load(tmp_path)
    paper = PromptTemplate.load("paper")
    assert t.parts["rules"] == "Keep right."
    assert {k: v for k, v in t.parts.items() if k != "rules"} == {
        k: v for k, v in paper.parts.items() if k != "rules"}
    assert (t.style, t.scene_format) == ("conservative", "paper")


def test_the_paper_length_variant_of_each_style_loads_without_a_warning(recwarn):
    assert paper_variant("default") == "paper"
    for style in ("default", "conservative", "aggressive", "refined"):
        t = PromptTemplate.load(paper_variant(style))
        assert t.style == style and t.scene_format == "paper"
    assert not [w for w in recwarn.list if issubclass(w.category, DeprecationWarning)]


@pytest.mark.parametrize("report", sorted((data_dir("models") / "students").glob("*.report.json")),
                         ids=lambda p: p.name)
def test_each_shipped_students_prompt_still_has_the_identity_it_was_fitted_under(report):
    """A shipped student is found by the hash of an identity that holds its prompt's name,
    scene format, style and fixed text; none of them moved with the rename."""
    rec = json.loads(report.read_text())
    t = PromptTemplate.load(rec["prompt"])
    mode = rec["identity"].rsplit(":", 1)[1]
    tail = f":{t.name}:{t.scene_format}:{t.style}:{prompt_digest(t, mode)}:{mode}"
    assert rec["identity"].endswith(tail), (rec["identity"], tail)
    found = shipped_student(rec["identity"][:-len(tail)] + tail)
    assert found is not None and found.name == rec["file"]


def _describe(capsys, *args: str) -> tuple[int, dict | None, str]:
    code = cli("describe", "--json", "--steps", "0", *args)
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else None), out.err


def test_env_config_sets_the_env_and_config_is_read_as_it_with_a_notice(tmp_path, capsys):
    f = tmp_path / "env.yml"
    f.write_text("lanes_count: 2\n")
    code, plain, err = _describe(capsys)
    assert code == 0 and len(plain["lanes"]) != 2 and err == ""
    code, new, err = _describe(capsys, "--env-config", str(f))
    assert code == 0 and len(new["lanes"]) == 2 and err == ""
    for old in (["--config", str(f)], [f"--config={f}"]):
        code, scene, err = _describe(capsys, *old)
        assert code == 0 and scene == new
        assert err.strip() == "note: --config is now --env-config; --config is read as " \
                              "--env-config until the next release"
    code, _, err = _describe(capsys, "--env-config", str(tmp_path / "missing.yml"))
    assert code == 2 and err.strip().endswith(f"config file {tmp_path / 'missing.yml'} not found")


def _command(name: str):
    from offline_llmrl.cli import app

    return typer.main.get_command(app).commands[name]


def _help(name: str, option: str) -> str:
    param = next(p for p in _command(name).params if option in getattr(p, "opts", [p.name]))
    return " ".join(param.help.split())


def test_the_help_names_the_env_config_and_the_proxy_credits_real_default():
    from offline_llmrl.rewards.settings import DEFAULT_CREDIT

    param = next(p for p in _command("describe").params if p.name == "config")
    assert param.opts == ["--env-config"] and "highway-env" in param.help
    text = _help("train", "--proxy-credit")
    marked = re.findall(r"(\w+) \([^()]*\bdefault\)", text)
    assert marked == [DEFAULT_CREDIT], text


def test_the_experiment_help_lists_every_shipped_grid():
    from offline_llmrl.experiments.grid import grid_names

    text = _help("experiment", "grid")
    listed = re.search(r"\(([^()]*)\)", text).group(1).split(", ")
    assert listed == grid_names() and len(listed) > 3
    assert all((Path(data_dir("experiments")) / f"{g}.yml").is_file() for g in listed)
