"""Names renamed for one meaning each, their old names still read for one release: the prompt
``default`` is now ``paper``, the adapter prompts ``student-<style>`` are ``adapter-<style>``
(and the judge's ``proxy/student-<objective>`` ``adapter-<objective>``), the module
``offline_llmrl.train`` is ``offline_llmrl.training`` (``offline_llmrl.train`` is the function),
``--config`` is now ``--env-config``; the shipped students keep their identities and released
runs still load, skip and evaluate; the help texts say what the code does."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import typer.main
import yaml
from conftest import cli

from offline_llmrl.paths import data_dir
from offline_llmrl.prompts import RENAMED, PromptTemplate, paper_variant, variants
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
    new = RENAMED.get(rec["prompt"], rec["prompt"])  # fitted under student-*, now adapter-*
    t = PromptTemplate.load(new)
    if rec["prompt"] in RENAMED:  # fitted before the rename: the old name still loads, warned
        with pytest.deprecated_call():
            old = PromptTemplate.load(rec["prompt"])
        assert old == t and t.identity_name == rec["prompt"]
    assert t.name == new
    mode = rec["identity"].rsplit(":", 1)[1]
    tail = f":{t.identity_name}:{t.scene_format}:{t.style}:{prompt_digest(t, mode)}:{mode}"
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


# ---- the adapter prompts: ``student-<style>`` is now ``adapter-<style>`` ----

ADAPTER_STYLES = ("default", "conservative", "aggressive", "lookahead-default",
                  "lookahead-conservative", "lookahead-aggressive")
REPORTED = Path(__file__).resolve().parents[1] / "results" / "reported"


def _prompt_notice(old: str, new: str) -> str:
    return (f"the prompt variant {old!r} is now called {new!r}; {old!r} is read as {new!r} "
            "until the next release")


def _deprecations(seen) -> list[str]:
    return [str(w.message) for w in seen if issubclass(w.category, DeprecationWarning)]


@pytest.mark.parametrize("style", ADAPTER_STYLES)
def test_an_adapter_prompt_is_adapter_and_its_old_name_reads_as_it(style, recwarn):
    from offline_llmrl import models
    from offline_llmrl.config import TrainConfig

    old, new = f"student-{style}", f"adapter-{style}"
    assert new in variants() and old not in variants()
    assert (data_dir("prompts") / new / "variant.yml").is_file()  # shipped under its new name
    t = PromptTemplate.load(new)
    assert t.name == new and not _deprecations(recwarn.list)
    with pytest.deprecated_call() as seen:
        was = PromptTemplate.load(old)
    assert was == t
    assert _deprecations(seen) == [_prompt_notice(old, new)]  # one line
    assert seen[0].filename == __file__  # it names the caller's line
    # one identity for both names: the one the shipped students were fitted under
    assert t.identity_name == was.identity_name == old
    # a released run's config.yml, or a grid, naming the old prompt: read as the new one, with
    # the adapter that learned it
    with pytest.deprecated_call(match=re.escape(_prompt_notice(old, new))):
        cfg = TrainConfig.from_dict({"llm": {"backend": "llama", "prompt": old}})
    assert cfg.llm.prompt == new and cfg.to_dict()["llm"]["prompt"] == new
    assert cfg.template == t
    assert models.adapter_file_for(old) == models.adapter_file_for(new) == (
        models.ADAPTER_FILE if "lookahead" in style else models.RULES_ADAPTER_FILE)


def test_a_variant_that_extends_an_old_adapter_prompt_reads_the_new_one(tmp_path):
    (tmp_path / "variant.yml").write_text("extends: student-lookahead-default\n")
    (tmp_path / "rules.txt").write_text("Keep right.\n")
    with pytest.deprecated_call(match=re.escape(_prompt_notice("student-lookahead-default",
                                                               "adapter-lookahead-default"))):
        t = PromptTemplate.load(tmp_path)
    base = PromptTemplate.load("adapter-lookahead-default")
    assert (t.scene_format, t.style, t.parts["cautions"]) == (
        base.scene_format, base.style, base.parts["cautions"])
    assert t.identity_name == t.name == tmp_path.name  # a folder of one's own: its own name


def test_the_defaults_name_the_adapter_prompts(recwarn):
    from offline_llmrl import api, models
    from offline_llmrl.config import default_prompt
    from offline_llmrl.experiments import grid as X

    assert models.DEFAULT_PROMPT == "adapter-lookahead-conservative"
    assert models.ADAPTER_PROMPTS == {models.ADAPTER_FILE: "adapter-lookahead-conservative",
                                      models.RULES_ADAPTER_FILE: "adapter-default"}
    if models.default_adapter_path() is None:
        pytest.skip("the shipped adapter is not in this installation")
    rules = str(models.default_adapter_path(models.RULES_ADAPTER_FILE))
    assert default_prompt(None, "llama") == "adapter-lookahead-conservative"
    assert default_prompt(None, "llama", adapter=rules) == "adapter-default"
    assert api.make_config(backend="llama").llm.prompt == "adapter-lookahead-conservative"
    # a grid cell that names no prompt, run on the bundled model (`experiment --backend llama`)
    g = X.override(X.parse_grid({"name": "g", "cells": [{"name": "a"}]}, "g.yml"), backend="llama")
    assert X.train_config(g.cells[0], 0).llm.prompt == "adapter-lookahead-conservative"
    assert not _deprecations(recwarn.list)


def _bundled_model_or_skip() -> None:
    pytest.importorskip("llama_cpp")
    from offline_llmrl import models

    if not models.default_model_path().exists() or models.default_adapter_path() is None:
        pytest.skip("bundled model or its adapter missing (offline-llmrl models fetch)")


@pytest.mark.parametrize("prompt,shipped", [
    (None, "7acf09ac19938bd2.pt"),  # the default configuration: adapter-lookahead-conservative
    ("student-lookahead-conservative", "7acf09ac19938bd2.pt"),
    ("adapter-default", "da5b12089739d3ec.pt"), ("student-default", "da5b12089739d3ec.pt")])
def test_a_run_on_the_bundled_model_starts_from_the_shipped_student_by_either_name(prompt,
                                                                                   shipped):
    """The backend and the reward student built as ``train`` builds them, on the real bundled
    model: the renamed prompt finds the student shipped for it under its old name."""
    _bundled_model_or_skip()
    from offline_llmrl.api import make_config
    from offline_llmrl.build import build_backend, build_labeller
    from offline_llmrl.cache import unwrap

    cfg = make_config(backend="llama", prompt=prompt)
    assert cfg.llm.prompt.startswith("adapter-")
    backend = build_backend(cfg)
    labeller = build_labeller(cfg, backend, progress=False)
    try:
        assert labeller.summary()["started_from"] == f"shipped {shipped}"
        assert labeller.student.labels > 1000 and labeller.student.identity.split(":")[-5] == (
            cfg.template.identity_name)
    finally:
        labeller.close()
        close = getattr(unwrap(backend), "close", None)
        if close is not None:
            close()


@pytest.mark.parametrize("name", ["headline", "rq3-10"])
@pytest.mark.parametrize("names", ["old", "new"])
def test_a_released_grid_skips_its_finished_runs_on_either_prompt_name(name, names, recwarn):
    """The released runs' config.yml name the old prompts, as their grids do: the runner finds
    each run finished with the same settings, and would with the new names in the grid too
    (only the prompts' values switched, the cells' names kept)."""
    from offline_llmrl.config import TrainConfig
    from offline_llmrl.experiments import grid as X
    from offline_llmrl.experiments.runner import plan, run_status
    from offline_llmrl.runs import RunFolder

    out = REPORTED / name
    if not (out / "grid.yml").is_file():
        pytest.skip(f"{out} is not in this checkout")
    text = (data_dir("experiments") / f"{name}.yml").read_text()
    if names == "new":
        text = re.sub(r"\bprompt: student-", "prompt: adapter-", text)
    grid = X.parse_grid(yaml.safe_load(text), f"{name}.yml")
    tasks = [t for t in plan(grid, out) if (Path(t["run"]) / "config.yml").is_file()]
    assert len(tasks) >= 30
    saved = {yaml.safe_load((Path(t["run"]) / "config.yml").read_text())["llm"]["prompt"]
             for t in tasks}
    assert any(p.startswith("student-") for p in saved)  # written before the rename
    kept = 0
    for t in tasks:
        cfg, run = TrainConfig.from_dict(t["config"]), RunFolder(Path(t["run"]))
        assert run.load_config().llm.prompt == cfg.llm.prompt, t["run"]
        if run.is_run():  # a release keeps the models of each cell's lowest seeds
            kept += 1
            assert run_status(run.path, cfg, t["episodes"], t["eval_seed"], t["judges"]) == \
                "done", t["run"]
    assert kept >= 9


def test_a_grid_recorded_under_the_old_prompt_names_is_run_on_in_chunks_of_seeds(tmp_path):
    """A grid run in chunks of seeds (``--seeds 0-4``, then ``--seeds 5-9``) whose first chunk
    recorded the old prompt names in grid.yml: the next chunk, with the new names, is the same
    grid, so the record keeps both chunks' seeds."""
    from offline_llmrl.experiments import grid as X
    from offline_llmrl.experiments.runner import recorded_grid

    def grid(seeds):
        return X.parse_grid({"name": "g", "seeds": seeds, "cells": [
            {"name": "a", "llm": {"backend": "llama", "prompt": "adapter-lookahead-default"}},
            {"name": "b", "llm": {"backend": "none"}, "reward": "env"}]}, "g.yml")

    first = grid([0, 1]).to_dict()
    first["cells"][0]["config"]["llm"]["prompt"] = "student-lookahead-default"  # as written then
    (tmp_path / "grid.yml").write_text(yaml.safe_dump(first, sort_keys=False))
    assert recorded_grid(grid([2, 3]), tmp_path)["seeds"] == [0, 1, 2, 3]
    first["cells"][0]["config"]["llm"]["prompt"] = "adapter-lookahead-aggressive"  # another grid
    (tmp_path / "grid.yml").write_text(yaml.safe_dump(first, sort_keys=False))
    assert recorded_grid(grid([2, 3]), tmp_path)["seeds"] == [2, 3]


def test_a_released_run_on_an_old_prompt_name_loads_and_evaluates():
    import offline_llmrl

    run = REPORTED / "headline" / "cells" / "dqn-llm__seed30"
    if not (run / "model.zip").is_file():
        pytest.skip(f"{run} is not in this checkout")
    from offline_llmrl.runs import RunFolder

    assert yaml.safe_load((run / "config.yml").read_text())["llm"]["prompt"] == (
        "student-lookahead-conservative")
    with pytest.deprecated_call(match="'student-lookahead-conservative' is now called "
                                      "'adapter-lookahead-conservative'"):
        cfg = RunFolder(run).load_config()
    assert cfg.llm.prompt == "adapter-lookahead-conservative"
    assert cfg.template.identity_name == "student-lookahead-conservative"
    res = offline_llmrl.evaluate(run, episodes=1)
    assert res["episodes"] == 1 and res["eval_seed"] == 10_000


# ---- the judge's adapter objectives: ``proxy/student-<objective>`` is ``adapter-<objective>`` ----

@pytest.mark.parametrize("objective", ["conservative", "aggressive"])
def test_the_judges_adapter_objective_is_adapter_and_its_old_name_reads_as_it(objective):
    from offline_llmrl.rewards.objectives import Objective, objectives

    old, new = f"student-{objective}", f"adapter-{objective}"
    assert new in objectives() and old not in objectives()
    taught = Objective.load(objective).adapter()
    assert taught.name == new and taught.episode_format == "marked"
    with pytest.deprecated_call() as seen:
        assert Objective.load(old) == taught
    assert _deprecations(seen) == [f"the objective {old!r} is now called {new!r}; {old!r} is "
                                   f"read as {new!r} until the next release"]
    with pytest.deprecated_call(match=r"Objective.student\(\) is now Objective.adapter\(\)"):
        assert Objective.load(objective).student() == taught


def test_the_finetune_styles_name_the_adapter_prompts(recwarn):
    from offline_llmrl.finetune.data import ADAPTER_VARIANTS, teacher_style, variant_for

    assert set(ADAPTER_VARIANTS) == {f"adapter-{s}" for s in ADAPTER_STYLES} <= set(variants())
    assert variant_for("default") == "adapter-default"  # the style, not the prompt `default`
    assert variant_for("conservative") == "adapter-conservative"
    assert variant_for("lookahead-aggressive") == "adapter-lookahead-aggressive"
    assert variant_for("adapter-default") == "adapter-default"
    assert not _deprecations(recwarn.list)
    with pytest.deprecated_call(match=re.escape(_prompt_notice("student-aggressive",
                                                               "adapter-aggressive"))):
        assert variant_for("student-aggressive") == "adapter-aggressive"
    assert all(teacher_style(v) == s for v, s in ADAPTER_VARIANTS.items())


def test_a_model_teacher_on_the_old_teacher_prompt_reads_the_adapter_prompt():
    """``--teacher-prompt student`` (the adapter's own prompt) is read as ``adapter``."""
    _bundled_model_or_skip()
    from offline_llmrl.cache import CachedBackend
    from offline_llmrl.finetune.data import Reprompted, make_teachers

    opts = {"adapter": "none", "n_threads": 1}
    own = make_teachers(["adapter-conservative"], "llama", "adapter", opts)
    assert isinstance(own["adapter-conservative"], CachedBackend)
    with pytest.deprecated_call(match="the teacher prompt 'student' is now called 'adapter'"):
        was = make_teachers(["adapter-conservative"], "llama", "student", opts)
    assert isinstance(was["adapter-conservative"], CachedBackend)
    paper = make_teachers(["adapter-conservative"], "llama", None, opts)
    assert isinstance(paper["adapter-conservative"], Reprompted)


def _all_params(command, path=()):
    import click

    for p in command.params:
        yield " ".join(path), p
    if isinstance(command, click.Group):
        for name, sub in command.commands.items():
            yield from _all_params(sub, (*path, name))


def test_no_help_text_calls_the_adapter_prompts_student():
    """--reward-student is the reward student; the prompts the adapters answer are adapter-*."""
    from offline_llmrl.cli import app

    helps = {(cmd, p.name): " ".join((getattr(p, "help", None) or "").split())
             for cmd, p in _all_params(typer.main.get_command(app))}
    stale = {k: h for k, h in helps.items() if re.search(r"student-|student \(the student", h)}
    assert not stale
    assert "`adapter-lookahead-conservative` for the bundled model" in _help("train", "--prompt")
    assert "adapter-lookahead-*" in _help("probe", "--teacher")


# ---- the module: ``offline_llmrl.train`` is the function, ``offline_llmrl.training`` the module ----

MODULE_NOTICE = ("offline_llmrl.train is now offline_llmrl.training; offline_llmrl.train is read "
                 "as offline_llmrl.training until the next release")


def test_train_is_the_function_and_training_the_module():
    import importlib
    import types

    import offline_llmrl
    import offline_llmrl.training as T

    assert offline_llmrl.train is T.train and not isinstance(offline_llmrl.train, types.ModuleType)
    import offline_llmrl.train  # noqa: F401  (the old module path: still importable)

    assert offline_llmrl.train is T.train  # importing it did not replace the function
    from offline_llmrl import train

    assert train is T.train
    with pytest.deprecated_call() as seen:
        from offline_llmrl.train import DeferredRolloutBuffer, hyperparams
    assert DeferredRolloutBuffer is T.DeferredRolloutBuffer and hyperparams is T.hyperparams
    assert _deprecations(seen) == [MODULE_NOTICE, MODULE_NOTICE]  # one line a name
    assert seen[0].filename == __file__
    old = importlib.import_module("offline_llmrl.train")
    with pytest.deprecated_call(match=re.escape(MODULE_NOTICE)):
        assert old.train is T.train
    with pytest.deprecated_call(), pytest.raises(AttributeError):
        old.nothing_here  # noqa: B018
    assert not hasattr(old, "__path__") and "DeferredLabels" in dir(old)


def test_the_package_exports_each_public_name_once():
    import offline_llmrl
    from offline_llmrl.api import evaluate, make_backend, make_config, make_env
    from offline_llmrl.config import TrainConfig
    from offline_llmrl.errors import OfflineLLMRLError
    from offline_llmrl.training import DeferredLabels, DeferredRolloutBuffer, train

    want = {"make_env": make_env, "make_backend": make_backend, "evaluate": evaluate,
            "make_config": make_config, "train": train, "TrainConfig": TrainConfig,
            "DeferredLabels": DeferredLabels, "DeferredRolloutBuffer": DeferredRolloutBuffer,
            "OfflineLLMRLError": OfflineLLMRLError}
    assert set(offline_llmrl.__all__) == set(want) | {"__version__"}
    assert set(offline_llmrl._LAZY) == set(want)
    for name, obj in want.items():
        assert getattr(offline_llmrl, name) is obj, name
        assert f"``{name}" in offline_llmrl.__doc__, name  # and the package's docstring names it
    space: dict = {}
    exec("from offline_llmrl import *", space)
    assert {k for k in space if k != "__builtins__"} == set(offline_llmrl.__all__)


def test_the_old_module_path_warns_in_a_fresh_interpreter_in_either_import_order():
    import subprocess
    import sys

    for first in ("import offline_llmrl.train", "import offline_llmrl"):
        code = (f"{first}; import offline_llmrl, types; "
                "assert not isinstance(offline_llmrl.train, types.ModuleType); "
                "from offline_llmrl.train import DeferredLabels; "
                "import offline_llmrl.training as T; "
                "assert DeferredLabels is T.DeferredLabels and offline_llmrl.train is T.train; "
                "print('ok')")
        out = subprocess.run([sys.executable, "-W", "always::DeprecationWarning", "-c", code],
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
        assert out.stderr.count(MODULE_NOTICE) == 1, out.stderr


def test_a_released_ppo_model_that_pickled_the_old_module_path_loads():
    """SB3 pickled PPO's rollout buffer class by its module path, offline_llmrl.train: the zip
    loads with the class from offline_llmrl.training (SB3 would drop what it cannot load)."""
    import warnings

    from offline_llmrl.runs import RunFolder
    from offline_llmrl.training import DeferredRolloutBuffer

    run = REPORTED / "defaults" / "cells" / "ppo-llm__seed0"
    if not (run / "model.zip").is_file():
        pytest.skip(f"{run} is not in this checkout")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        model = RunFolder(run).load_model(device="cpu")
    assert model.rollout_buffer_class is DeferredRolloutBuffer
    assert MODULE_NOTICE in [str(w.message) for w in seen]
    assert not [w for w in seen if "deserialize" in str(w.message)]
