"""Experiment grids end to end on tiny runs: outputs, tables against the CSV, resume, report page."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import cli

from offline_llmrl.experiments import grid as X
from offline_llmrl.prompts import variants

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
TINY = {"policy_kwargs": {"net_arch": [8]},
        "dqn": {"learning_starts": 16, "buffer_size": 500, "batch_size": 8},
        "ppo": {"n_steps": 32, "batch_size": 16, "n_epochs": 1}}
HEADER_TO_METRIC = {header: key for key, (header, _) in X.METRICS.items()}
INTERVAL = re.compile(r"^(-?\d+\.\d{3})(?: \[(-?\d+\.\d{3}), (-?\d+\.\d{3})\])?$")


pytestmark = pytest.mark.usefixtures("fewer_resamples")



def run_grid_cli(root: Path, *args: str) -> None:
    """The CLI with an isolated decision cache; tiny hyperparameters written beside the output."""
    hp = root / "tiny.yml"
    hp.write_text(yaml.safe_dump(TINY))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(root / "decisions.sqlite"))
        assert cli("experiment", *args, "--hyperparams", hp) == 0


@pytest.fixture(scope="module")
def rq1(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rq1")
    run_grid_cli(root, "rq1", "--out", root / "out", "--timesteps", "64", "--seeds", "0,1",
                 "--episodes", "1")
    return root / "out"


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def md_tables(text: str) -> dict[str, list[dict[str, str]]]:
    """``## title`` -> rows of the Markdown table under it, as header -> cell text."""
    tables: dict[str, list[dict[str, str]]] = {}
    title, header = None, None
    for line in text.splitlines():
        if line.startswith("## "):
            title, header = line[3:].strip(), None
            tables[title] = []
        elif line.startswith("|") and title is not None:
            cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
            if header is None:
                header = cells
            elif not set(line) <= set("|-"):
                tables[title].append(dict(zip(header, cells, strict=True)))
    return tables


def expected(values: list[str]) -> str:
    """The mean over seeds as a table prints its point estimate."""
    xs = [float(v) for v in values if v not in ("", "nan")]
    return f"{statistics.fmean(xs):.3f}" if xs else "–"


def point(text: str) -> str:
    """A table cell's point estimate; the cell is ``value [low, high]`` around it (or the
    value alone for one run, or ``–``)."""
    if text == "–":
        return text
    m = INTERVAL.match(text)
    assert m, text
    if m.group(2) is not None:
        assert float(m.group(2)) - 1e-3 <= float(m.group(1)) <= float(m.group(3)) + 1e-3, text
    return m.group(1)


def check_outputs(out: Path, grid: X.Grid, seeds: list[int], videos: bool) -> list[dict[str, str]]:
    """Every output exists and holds numbers; every table cell is the mean over seeds of the
    CSV with its interval."""
    rows = read_csv(out / "results.csv")
    assert len(rows) == len(grid.cells) * len(seeds)
    want = {(c.name, s) for c in grid.cells for s in seeds}
    assert {(r["cell"], int(r["seed"])) for r in rows} == want
    for r in rows:
        for m in ("mean_env_reward", "collision_rate", "mean_speed", "lane_changes_per_episode",
                  "rules_agreement", "last20_env_return", "train_wall_s"):
            assert math.isfinite(float(r[m])), (r["cell"], m, r[m])
        assert (out / r["run"] / "model.zip").is_file() and (out / r["run"] / "eval.json").is_file()
        # the row's figures are its run's evaluation episodes, pooled again here
        eps = json.loads((out / r["run"] / "eval.json").read_text())["per_episode"]
        assert len(eps) == int(r["eval_episodes"]) >= 1
        steps = sum(e["length"] for e in eps)
        assert float(r["collision_rate"]) == pytest.approx(sum(e["crashed"] for e in eps) / len(eps))
        assert float(r["mean_env_reward"]) == pytest.approx(statistics.fmean(e["return"] for e in eps))
        assert float(r["mean_speed"]) == pytest.approx(
            sum(e["mean_speed"] * e["length"] for e in eps) / steps)
        assert float(r["rules_agreement"]) == pytest.approx(
            sum(e["rules_agreement"] * e["length"] for e in eps) / steps)
    tables = md_tables((out / "results.md").read_text())
    assert list(tables) == [t.title for t in grid.tables]
    for t in grid.tables:
        body = tables[t.title]
        assert [b["cell"] for b in body] == [c.name for c in grid.table_cells(t)]
        for b in body:
            mine = [r for r in rows if r["cell"] == b["cell"]]
            assert b["runs"] == f"{len(mine)}/{len(seeds)}"
            for header, text in b.items():
                if header in HEADER_TO_METRIC:
                    assert point(text) == expected([r[HEADER_TO_METRIC[header]] for r in mine]), \
                        (b, header)
            assert b[X.METRICS[t.metrics[0]][0]] != "–"
    for name in grid.figures:
        png = out / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    html = (out / "report.html").read_text()
    srcs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert srcs and all((out / s).is_file() for s in srcs), srcs
    assert all(not s.startswith(("/", "file:", "http")) for s in srcs)
    for c in grid.cells:
        video = X.find_video(X.run_dir(out, c.name, seeds[0]))
        assert (video is not None) == videos
        if video is not None:
            assert video.stat().st_size > 1000 and video.relative_to(out).as_posix() in html
    return rows


@pytest.mark.slow
def test_named_grids_are_shipped_and_parse():
    assert {"rq1", "rq2", "rq3"} <= set(X.grid_names())
    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert '"experiments" = "offline_llmrl/_data/experiments"' in pyproject
    rq1, rq2, rq3 = (X.load_grid(n) for n in ("rq1", "rq2", "rq3"))
    cfg = {c.name: X.train_config(c, 0) for c in rq1.cells}
    assert (cfg["dqn-env"].algo, cfg["dqn-env"].reward.name, cfg["dqn-env"].llm.backend) == \
        ("dqn", "env", "none")
    assert (cfg["ppo-env"].algo, cfg["ppo-env"].llm.backend) == ("ppo", "none")
    assert (cfg["dqn-llm"].reward.name, cfg["dqn-llm"].llm.backend) == ("combined", "rules")
    assert len(rq1.seeds) >= 3 and rq1.episodes == 50 and rq1.eval_seed == 10_000
    rewards = {c.name: c.config["reward"]["name"] for c in rq2.cells}
    assert rewards["absolute"] == "absolute" and rewards["next-best"] == "next-best"
    sweep = sorted(c.config["reward"]["weights"]["c"] for c in rq2.cells
                   if c.name.startswith("combined"))
    assert len(sweep) >= 3 and all(c.config["reward"]["weights"]["a"] == 1.0 for c in rq2.cells
                                   if c.config["reward"]["name"] == "combined")
    prompts = sorted(c.config["llm"]["prompt"] for c in rq3.cells)
    assert prompts == ["aggressive", "conservative", "paper", "refined"]
    assert set(prompts) <= set(variants())
    assert len({c.config["llm"]["backend"] for c in rq3.cells}) == 1
    local = X.load_grid("rq3-local")
    assert sorted(c.config["llm"]["prompt"] for c in local.cells) == [
        "adapter-aggressive", "adapter-conservative", "adapter-default"]
    assert {c.config["llm"]["backend"] for c in local.cells} == {"llama"}
    versus = X.load_grid("local-vs-rules")
    assert {c.name: c.config["llm"]["backend"] for c in versus.cells} == {
        "dqn-llama": "llama", "dqn-rules": "rules"}
    assert {c.config["llm"]["prompt"] for c in versus.cells} == {"adapter-default"}
    for g in (rq1, rq2, rq3, local, versus):
        X.validate(g)


def test_the_ten_seed_grids_measure_the_settled_defaults():
    """defaults, rq2-10, rq3-10 and safety-10: 10 seeds x 20k steps trained on EnvPool,
    evaluated on 50 held-out highway-env episodes, every LLM cell the bundled model with a
    look-ahead prompt. The defaults grid's dqn-llm is what `train --backend llama --reward
    combined` runs on a fresh set-up (the default prompt, c = 3, a fresh reward student, no
    decision cache), student-start's fresh-cold-cache setting for setting; rq2-10's
    combined-c3, safety-10's dqn-llm and the sim grid's LLM cells are the agent of the former
    default prompt with its shipped student (rq3-10's default style). Twins share finished
    runs, copied in, which the runner skips as theirs (a run whose config.yml differs is
    refused)."""
    from offline_llmrl import models
    from offline_llmrl.config import TrainConfig, default_prompt
    from offline_llmrl.rewards.step import default_weights

    grids = {name: X.load_grid(name) for name in ("defaults", "rq2-10", "rq3-10", "safety-10",
                                                  "student-start")}
    cfgs = {}
    for name, g in grids.items():
        X.validate(g)
        assert g.seeds == list(range(10)) and g.episodes == 50 and g.eval_seed == 10_000
        for c in g.cells:
            cfg = X.train_config(c, 0)
            assert (cfg.timesteps, cfg.sim, cfg.eval_sim) == (20000, "envpool", "highway-env")
            if cfg.llm.backend == "llama":
                assert cfg.llm.prompt.startswith("adapter-lookahead-")
            else:  # the model-free backends only in the safety grid
                assert cfg.llm.backend == "none" or name == "safety-10"
            cfgs[name, c.name] = cfg
    base = cfgs["defaults", "dqn-llm"]
    assert default_weights(base.reward.weights)["c"] == 3.0
    assert base.llm.prompt == models.DEFAULT_PROMPT == default_prompt(None, "llama")
    plain = TrainConfig.from_dict({"reward": {"name": "combined"}, "llm": {"backend": "llama"}})
    # the defaults grid measured the former default: an untrained student, the look-ahead twin
    # standing in, the budget pace; the provenance grid measures today's beside it
    assert base.reward == plain.reward and base.llm.student == "fresh"
    assert (base.llm.stand_in, base.llm.pace, plain.llm.stand_in, plain.llm.pace,
            plain.llm.student) == ("twin", "budget", "none", "faithful", "shipped")
    prov = X.load_grid("provenance")
    X.validate(prov)
    cells = {c.name: X.train_config(c, 0) for c in prov.cells}
    assert cells["dqn-llm-former"].to_dict() == base.to_dict()
    now = plain.to_dict()
    assert cells["dqn-llm"].to_dict() == {**base.to_dict(), "llm": {
        **now["llm"], "prompt": base.llm.prompt, "cache": False}}
    # a new machine's decision cache is empty; the grid runs without one, so its runs do not
    # depend on what this machine asked the model before
    assert not base.llm.cache and plain.llm.cache
    # setting for setting, as the runner compares a finished run's config.yml with its cell
    assert cfgs["student-start", "fresh-cold-cache"].to_dict() == base.to_dict()
    llm = base.to_dict()["llm"]
    assert cfgs["student-start", "shipped-cold-cache"].to_dict() == {
        **base.to_dict(), "llm": {**llm, "student": "shipped"}}
    assert cfgs["rq3-10", "student-lookahead-conservative"].to_dict() == {
        **base.to_dict(), "llm": {**llm, "cache": True}}
    former = cfgs["rq3-10", "student-lookahead-default"]
    assert former.to_dict() == {**base.to_dict(), "llm": {
        **llm, "prompt": "adapter-lookahead-default", "student": "shipped", "cache": True}}
    for twin in (cfgs["rq2-10", "combined-c3"], cfgs["safety-10", "dqn-llm"]):
        assert twin.to_dict() == former.to_dict()
    assert cfgs["safety-10", "dqn-env"].to_dict() == cfgs["defaults", "dqn-env"].to_dict()
    shaped = {c: cfgs["safety-10", c] for c in ("dqn-rules", "dqn-lookahead")}
    assert {c: cfg.llm.backend for c, cfg in shaped.items()} == {"dqn-rules": "rules",
                                                                 "dqn-lookahead": "lookahead"}
    # the same reward and weights as the default agent: only the backend differs
    assert all(cfg.reward == base.reward for cfg in shaped.values())
    assert {c.name for c in grids["rq2-10"].cells} == {
        "absolute", "next-best", "combined-c0.5", "combined-c1", "combined-c3"}
    # the simulators' parity grid measures two of these agents: its EnvPool cells are the env
    # DQN and the former default, its highway-env cells differ from them in the training sim alone
    sim = X.load_grid("sim")
    X.validate(sim)
    par = {c.name: X.train_config(c, 0).to_dict() for c in sim.cells}
    assert par["env-envpool"] == cfgs["defaults", "dqn-env"].to_dict()
    assert par["llm-envpool"] == former.to_dict()
    for agent in ("env", "llm"):
        assert {**par[f"{agent}-highway-env"], "sim": "envpool"} == par[f"{agent}-envpool"]
        assert par[f"{agent}-highway-env"]["sim"] == "highway-env"
    # the scenarios grid's pairs: each scenario's env DQN, and the default agent on that
    # scenario, setting for setting but for the env, the simulator (highway-env: the scene
    # reads junctions from its road) and, in the llm cells, the adapter taught on the mix
    scen = X.load_grid("scenarios")
    X.validate(scen)
    pairs = {c.name: X.train_config(c, 0).to_dict() for c in scen.cells}
    for name, cfg in pairs.items():
        want = cfgs["defaults", "dqn-llm" if name.endswith("-llm") else "dqn-env"].to_dict()
        assert cfg["env_id"] != "highway-fast-v0" and cfg["sim"] == "highway-env", name
        if name.endswith("-llm"):
            assert want["llm"]["options"] == {}
            want["llm"]["options"] = {"adapter": "highway-135m-mix-r1.gguf"}
        assert cfg == {**want, "env_id": cfg["env_id"], "sim": "highway-env"}, name
    assert {c.rsplit("-", 1)[0] for c in pairs} == {"merge", "roundabout", "exit", "two-way",
                                                     "intersection"}
    # its screens: the env cells are its own, the llm cells its own but for the prompt
    screens = X.load_grid("scenario-screens")
    X.validate(screens)
    assert (screens.seeds, screens.episodes, screens.eval_seed) == (scen.seeds, 50, 10_000)
    for c in screens.cells:
        cfg = X.train_config(c, 0).to_dict()
        if c.name.endswith("-env"):
            assert cfg == pairs[c.name], c.name
            continue
        base, _, style = c.name.rpartition("-")
        twin = pairs[base]
        prompt = f"adapter-lookahead-{style}"
        assert style != "conservative" and cfg["llm"]["prompt"] == prompt, c.name
        assert cfg == {**twin, "llm": {**twin["llm"], "prompt": prompt}}
        assert screens.reference_of(c.name).name == base.replace("-llm", "-env")
    # the intersection and the two-way road at the paper's weights: the scenarios grid's cells
    # but for c (and the prompt's style)
    for scenario, default_style in (("intersection", "conservative"), ("two-way", None)):
        weights = X.load_grid(f"{scenario}-weights")
        X.validate(weights)
        assert (weights.seeds, weights.episodes, weights.eval_seed) == (scen.seeds, 50, 10_000)
        assert {c.name for c in weights.cells} > {f"{scenario}-env"}
        for c in weights.cells:
            cfg = X.train_config(c, 0).to_dict()
            if c.name == f"{scenario}-env":
                assert cfg == pairs[c.name]
                continue
            twin = pairs[f"{scenario}-llm"]
            style = next((s for s in ("aggressive", "default") if f"-{s}-" in c.name),
                         default_style)
            assert style is not None, c.name
            assert cfg["reward"]["weights"] == {"c": 1.0}, c.name
            assert cfg == {**twin, "reward": {**twin["reward"], "weights": {"c": 1.0}},
                           "llm": {**twin["llm"], "prompt": f"adapter-lookahead-{style}"}}, c.name
            assert weights.reference_of(c.name).name == f"{scenario}-env"
    # the intersection on the env reward less a cost off the answer: the scenarios grid's cell
    # but for the reward (and the aggressive style), its env cell the scenarios grid's
    env_llm = X.load_grid("intersection-env-llm")
    X.validate(env_llm)
    assert (env_llm.seeds, env_llm.episodes, env_llm.eval_seed) == (scen.seeds, 50, 10_000)
    cells = {c.name: X.train_config(c, 0).to_dict() for c in env_llm.cells}
    assert cells.pop("intersection-env") == pairs["intersection-env"]
    twin = pairs["intersection-llm"]
    aggressive = {**twin, "llm": {**twin["llm"], "prompt": "adapter-lookahead-aggressive"}}
    assert cells == {
        "intersection-env-llm-aggressive": {**aggressive,
                                            "reward": {**twin["reward"], "name": "env-llm"}},
        "intersection-env-llm-aggressive-c1": {
            **aggressive, "reward": {**twin["reward"], "name": "env-llm", "weights": {"c": 1.0}}}}
    for name in cells:
        assert env_llm.reference_of(name).name == "intersection-env"
    # the same reward on the other four scenarios: each LLM cell the scenarios grid's but for the
    # reward (and, on two-way, the screened default style), each env cell the scenarios grid's
    others = X.load_grid("scenarios-env-llm")
    X.validate(others)
    assert (others.seeds, others.episodes, others.eval_seed) == (scen.seeds, 50, 10_000)
    cells = {c.name: X.train_config(c, 0).to_dict() for c in others.cells}
    styles = {"merge": "conservative", "roundabout": "conservative", "exit": "conservative",
              "two-way": "default"}
    assert set(cells) == {n for s, style in styles.items()
                          for n in (f"{s}-env", f"{s}-env-llm-{style}")}
    for scenario, style in styles.items():
        assert cells[f"{scenario}-env"] == pairs[f"{scenario}-env"]
        twin = pairs[f"{scenario}-llm"]
        assert cells[f"{scenario}-env-llm-{style}"] == {
            **twin, "reward": {**twin["reward"], "name": "env-llm"},
            "llm": {**twin["llm"], "prompt": f"adapter-lookahead-{style}"}}
        assert others.reference_of(f"{scenario}-env-llm-{style}").name == f"{scenario}-env"
    # the conservative prompt read again on training seeds no grid above used, under the same
    # protocol: its cells are rq3-10's conservative style and the defaults grid's env DQN
    held = X.load_grid("conservative-heldout")
    X.validate(held)
    assert held.seeds == list(range(10, 20)) and (held.episodes, held.eval_seed) == (50, 10_000)
    assert not set(held.seeds) & {s for g in grids.values() for s in g.seeds}
    twin = {c.name: X.train_config(c, 0).to_dict() for c in held.cells}
    assert twin["dqn-env"] == cfgs["defaults", "dqn-env"].to_dict()
    assert twin["dqn-llm-conservative"] == cfgs["rq3-10", "student-lookahead-conservative"].to_dict()


@pytest.mark.slow
def test_overrides_touch_only_llm_cells_and_split_hyperparams():
    g = X.override(X.load_grid("rq1"), backend="llama", timesteps=80, seeds=[3, 4], episodes=7,
                   hyperparams=TINY)
    cfg = {c.name: c.config for c in g.cells}
    assert cfg["dqn-env"]["llm"]["backend"] == "none" and cfg["dqn-llm"]["llm"]["backend"] == "llama"
    assert {c["timesteps"] for c in cfg.values()} == {80} and g.seeds == [3, 4] and g.episodes == 7
    assert cfg["ppo-env"]["hyperparams"] == {"policy_kwargs": {"net_arch": [8]}, **TINY["ppo"]}
    assert cfg["dqn-env"]["hyperparams"]["learning_starts"] == 16
    assert "n_steps" not in cfg["dqn-env"]["hyperparams"]
    assert X.parse_seeds("0-2,5") == [0, 1, 2, 5]


def test_model_options_reach_only_the_cells_that_run_a_model():
    """``--model`` on local-vs-rules: the llama cell gets it, its rules teacher is left alone."""
    g = X.override(X.load_grid("local-vs-rules"), backend_options={"model": "m.gguf"})
    opts = {c.name: X.train_config(c, 0).llm.options for c in g.cells}
    assert opts == {"dqn-llama": {"model": "m.gguf"}, "dqn-rules": {}}
    X.validate(X.override(X.load_grid("rq1"), backend_options={"n_threads": 2}))


def test_a_grid_in_the_flat_layout_of_older_files_still_parses():
    grid = X.parse_grid({
        "defaults": {"backend": "rules", "timesteps": 10, "prompt": "conservative"},
        "cells": [{"name": "c{c}", "reward": "combined", "weights": {"a": 1.0},
                   "sweep": {"weights.c": [0.5, 2.0]}}],
        "tables": [{"metrics": ["llm_agreement"]}]}, "old.yml")
    cfgs = [X.train_config(c, 0) for c in grid.cells]
    assert [c.name for c in grid.cells] == ["c0.5", "c2"]
    assert [(c.reward.name, c.reward.weights, c.llm.backend, c.llm.prompt) for c in cfgs] == [
        ("combined", {"a": 1.0, "c": 0.5}, "rules", "conservative"),
        ("combined", {"a": 1.0, "c": 2.0}, "rules", "conservative")]
    assert grid.tables[0].metrics == ["rules_agreement"]
    with pytest.raises(X.ExperimentError, match="unknown setting 'backnd'"):
        X.parse_grid({"cells": [{"name": "x", "backnd": "rules"}]}, "typo.yml")


@pytest.mark.parametrize("args, words", [
    (["experiment", "rq9"], ["rq1", "rq2", "rq3"]),
    (["experiment", "rq1", "--executor", "dask"], ["local", "ray"]),
    (["experiment", "rq1", "--seeds", "a,b"], ["0,1,2"]),
    (["experiment", "rq1", "--jobs", "0"], ["--jobs"]),
    (["experiment", "rq1", "--backend", "none"], ["rules", "llama"]),
    (["report", "."], ["grid.yml"]),
    (["video", ".", "--format", "avi"], ["mp4", "gif"]),
])
def test_bad_input_is_one_line_and_exit_2(args, words, capsys):
    assert cli(*args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and all(w in err for w in words), err


@pytest.mark.slow
def test_bad_grid_file_names_the_cell_and_valid_fields(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("cells:\n  - {name: x, algo: dqn, rewrd: env}\n")
    assert cli("experiment", bad, "--out", tmp_path / "o") == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "rewrd" in err and "reward" in err
    bad.write_text("cells:\n  - {name: x, reward: combined, backend: none}\n")
    assert cli("experiment", bad, "--out", tmp_path / "o") == 2
    assert "cell x" in capsys.readouterr().err


@pytest.mark.slow
def test_rq1_outputs_hold_numbers_and_tables_match_csv(rq1):
    grid = X.load_experiment(rq1)
    rows = check_outputs(rq1, grid, [0, 1], videos=True)
    assert {r["backend"] for r in rows if r["cell"] != "dqn-llm"} == {"none"}
    assert {r["algo"] for r in rows} == {"dqn", "ppo"}
    assert all(r["eval_episodes"] == "1" for r in rows)


@pytest.mark.slow
def test_safety_grid_names_its_backends_and_screens_on_one_seed():
    safety = X.load_grid("safety")
    X.validate(safety)
    cells = {c.name: c for c in safety.cells}
    backend = {n: c.config["llm"]["backend"] for n, c in cells.items()}
    assert backend["dqn-env"] == "none" and backend["combined-rules"] == "rules"
    assert backend["combined-lookahead"] == "lookahead" and backend["llama-lookahead"] == "llama"
    assert cells["llama-lookahead"].config["llm"]["prompt"] == "adapter-lookahead-default"
    assert X.train_config(cells["dqn-env"], 0).timesteps == 20000 and safety.seeds == [0, 1, 2]
    screens = {n for n, c in cells.items() if c.max_seeds == 1}
    assert screens == {"combined-lookahead-b4", "combined-lookahead-c3"}
    assert cells["combined-lookahead-b4"].config["reward"]["weights"] == {"b": 4.0, "c": 1.0}


@pytest.mark.slow
def test_a_screening_cell_runs_only_its_first_seeds(tmp_path):
    """``max_seeds: 1``: one run of that cell, the others on every seed; the table says 1/1."""
    grid = tmp_path / "screen.yml"
    grid.write_text(yaml.safe_dump({
        "name": "screen", "seeds": [0, 1], "episodes": 1, "video": False,
        "defaults": {"timesteps": 30, "llm": {"backend": "rules"}},
        "cells": [{"name": "full", "reward": {"name": "env"}, "llm": {"backend": "none"}},
                  {"name": "screen", "reward": {"name": "combined"}, "max_seeds": 1}]}))
    out = tmp_path / "out"
    run_grid_cli(tmp_path, grid, "--out", out)
    assert sorted(p.name for p in (out / "cells").iterdir()) == [
        "full__seed0", "full__seed1", "screen__seed0"]
    md = (out / "results.md").read_text()
    assert "| screen | 1/1 |" in md and "| full | 2/2 |" in md
    assert "3 of 3 runs finished" in md and "1 screening cells on their first 1 seed(s)" in md
    with pytest.raises(X.ExperimentError, match="max_seeds must be a whole number"):
        X.parse_grid({"cells": [{"name": "x", "max_seeds": 0}]}, "bad.yml")


@pytest.mark.slow
def test_proxy_grid_judges_the_same_evaluation_episodes_by_each_judge(tmp_path):
    proxy = X.load_grid("proxy")
    cfg = {c.name: X.train_config(c, 0) for c in proxy.cells}
    assert {n: (c.reward.name, c.llm.backend) for n, c in cfg.items()} == {
        "dqn-env": ("env", "none"), "proxy-rules": ("proxy", "rules"),
        "proxy-llama": ("proxy", "llama")}
    assert proxy.judges == {"objective": "conservative", "by": ["rules", "llama"]}
    assert cfg["proxy-rules"].timesteps == 5000 and len(proxy.seeds) == 3
    assert cfg["proxy-rules"].reward.credit == "last"
    X.validate(proxy)

    grid = tmp_path / "judged.yml"
    grid.write_text(yaml.safe_dump({
        "name": "judged", "seeds": [0], "episodes": 2, "video": False,
        "judges": {"objective": "aggressive", "by": ["rules"]},
        "defaults": {"timesteps": 40, "env_config": {"duration": 5}},
        "cells": [{"name": "env", "reward": {"name": "env"}, "llm": {"backend": "none"}},
                  {"name": "proxy", "reward": {"name": "proxy", "objective": "aggressive"},
                   "llm": {"backend": "rules"}}],
        "tables": [{"title": "t", "metrics": ["yes_rate_rules", "lane_changes_per_min",
                                              "collision_rate"]}]}))
    out = tmp_path / "out"
    run_grid_cli(tmp_path, grid, "--out", out)
    for cell in ("env", "proxy"):
        ev = json.loads((out / "cells" / f"{cell}__seed0" / "eval.json").read_text())
        assert ev["judge_objective"] == "aggressive" and ev["judged_episodes"] == 2
        assert [v["seed"] for v in ev["verdicts"]] == [10_000, 10_001]
        assert ev["judged_collision_rate"] == ev["collision_rate"]  # the same episodes
        assert ev["yes_rate_rules"] == sum(v["rules"] for v in ev["verdicts"]) / 2
        assert all(v["rules"] == (not v["reasons"]) for v in ev["verdicts"])
    assert "Yes (rules judge)" in (out / "results.md").read_text()
    with pytest.raises(X.ExperimentError, match="unknown judge 'gpt'"):
        X.parse_grid({"cells": [{"name": "x"}], "judges": {"by": ["gpt"]}}, "bad.yml")


@pytest.mark.slow
def test_rq2_sweeps_the_llm_weight(tmp_path):
    out = tmp_path / "out"
    run_grid_cli(tmp_path, "rq2", "--out", out, "--timesteps", "40", "--seeds", "0",
                 "--episodes", "1", "--no-video")
    rows = check_outputs(out, X.load_experiment(out), [0], videos=False)
    weights = {r["cell"]: r["weight_c"] for r in rows}
    assert weights["combined-c0.5"] == "0.5" and weights["combined-c2"] == "2.0"
    assert weights["absolute"] == "" and {r["reward"] for r in rows} == \
        {"absolute", "next-best", "combined"}


def my_grid(tmp_path: Path, cells: list[dict]) -> Path:
    grid = tmp_path / "my-grid.yaml"
    grid.write_text(yaml.safe_dump({
        "name": "mine", "title": "A custom grid", "seeds": [0], "episodes": 1, "video": False,
        "defaults": {"timesteps": 40, "backend": "rules", "algo": "dqn"}, "cells": cells}))
    return grid


@pytest.mark.slow
def test_grid_file_runs_in_parallel_processes(tmp_path):
    grid = my_grid(tmp_path, [{"name": "env", "label": "DQN, env", "reward": "env", "backend": "none"},
                              {"name": "llm", "label": "DQN, combined", "reward": "combined"}])
    out = tmp_path / "out"
    run_grid_cli(tmp_path, grid, "--out", out, "--jobs", "2")
    rows = check_outputs(out, X.load_experiment(out), [0], videos=False)
    assert {r["backend"] for r in rows} == {"none", "rules"}


@pytest.mark.slow
def test_rq3_compares_prompt_variants(tmp_path):
    out = tmp_path / "out"
    run_grid_cli(tmp_path, "rq3", "--out", out, "--timesteps", "40", "--seeds", "0",
                 "--episodes", "1", "--no-video")
    grid = X.load_experiment(out)
    rows = check_outputs(out, grid, [0], videos=False)
    assert sorted(r["prompt"] for r in rows) == sorted(c.config["llm"]["prompt"] for c in grid.cells)
    table = next(iter(md_tables((out / "results.md").read_text()).values()))
    assert {"lane changes / episode", "time headway [s]", "headway < 1 s", "speed [m/s]",
            "collision rate", "rules agreement"} <= set(table[0])


@pytest.mark.slow
def test_rerun_skips_finished_and_resumes_killed_runs(rq1, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(rq1, out)
    untouched = X.run_dir(out, "ppo-env", 1) / "model.zip"
    before = untouched.stat().st_mtime_ns
    (X.run_dir(out, "dqn-env", 1) / "eval.json").unlink()
    killed = X.run_dir(out, "dqn-llm", 1)
    (killed / "model.zip").unlink()
    (killed / "summary.json").unlink()
    capsys.readouterr()
    run_grid_cli(tmp_path, "rq1", "--out", out, "--timesteps", "64", "--seeds", "0,1",
                 "--episodes", "1")
    log = capsys.readouterr().out
    assert "4 of 6 runs already finished" in log
    assert "dqn-env seed 1: evaluated" in log and "dqn-llm seed 1: trained and evaluated" in log
    assert untouched.stat().st_mtime_ns == before
    check_outputs(out, X.load_experiment(out), [0, 1], videos=True)


@pytest.mark.slow
def test_a_grid_run_in_chunks_of_seeds_is_reported_and_released_whole(rq1, tmp_path, capsys):
    """``--seeds 1`` after ``--seeds 0,1`` (or 0-4 after 5-9): grid.yml keeps the earlier
    chunk's seeds beside the new one's, so the report and a release cover every finished run,
    not the last chunk's; a run of the grid with other settings records its own seeds only."""
    from offline_llmrl.experiments.release import plan_release

    out = tmp_path / "out"
    shutil.copytree(rq1, out)
    capsys.readouterr()
    run_grid_cli(tmp_path, "rq1", "--out", out, "--timesteps", "64", "--seeds", "1",
                 "--episodes", "1")
    log = capsys.readouterr().out
    assert "trained" not in log and log.count("finished before, skipped") == 3
    grid = X.load_experiment(out)
    assert grid.seeds == [0, 1]
    check_outputs(out, grid, [0, 1], videos=True)  # results.csv: both seeds' runs
    assert plan_release(out, tmp_path / "rel").runs == 6
    # another setting (here the episodes): the record is that run's grid, not a union
    from offline_llmrl.experiments.runner import recorded_grid

    same = dict(timesteps=64, episodes=1, hyperparams=TINY)  # as run_grid_cli ran it
    assert recorded_grid(X.override(X.load_grid("rq1"), seeds=[3], **same), out)["seeds"] == [
        0, 1, 3]
    other = X.override(X.load_grid("rq1"), seeds=[1], **{**same, "episodes": 2})
    assert recorded_grid(other, out)["seeds"] == [1]
    # what only the report reads (a label, a cell's reference, the title) keeps the union
    relabelled = X.override(X.load_grid("rq1"), seeds=[3], **same)
    relabelled.title, relabelled.cells[1].label = "renamed", "another label"
    relabelled.cells[1].reference = relabelled.cells[0].name
    assert recorded_grid(relabelled, out)["seeds"] == [0, 1, 3]


def _as_written_before_the_sections(run: Path) -> float:
    """Rewrite a finished cell as an older version wrote it; returns its agreement figure."""
    cfg = yaml.safe_load((run / "config.yml").read_text())
    reward, llm = cfg.pop("reward"), cfg.pop("llm")
    flat = {**cfg, "reward": reward["name"], "weights": reward["weights"],
            "objective": reward["objective"], "proxy_weights": reward["proxy_weights"],
            "backend": llm["backend"], "prompt": llm["prompt"], "scene": llm["scene"],
            "backend_options": llm["options"], "cache": llm["cache"], "overlap": llm["overlap"]}
    (run / "config.yml").write_text(yaml.safe_dump(flat, sort_keys=False))
    ev = json.loads((run / "eval.json").read_text())
    ev["llm_agreement"] = ev.pop("rules_agreement")
    (run / "eval.json").write_text(json.dumps(ev))
    return ev["llm_agreement"]


@pytest.mark.slow
def test_cells_finished_by_an_older_version_are_skipped_and_reported(rq1, tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(rq1, out)
    grid = X.load_experiment(out)
    agreement = {(c.name, s): _as_written_before_the_sections(X.run_dir(out, c.name, s))
                 for c in grid.cells for s in grid.seeds}
    capsys.readouterr()
    run_grid_cli(tmp_path, "rq1", "--out", out, "--timesteps", "64", "--seeds", "0,1",
                 "--episodes", "1")
    assert "6 of 6 runs already finished" in capsys.readouterr().out
    rows = read_csv(out / "results.csv")
    assert {(r["cell"], int(r["seed"])): float(r["rules_agreement"]) for r in rows} == agreement
    assert {r["backend"] for r in rows} == {"none", "rules"}


@pytest.mark.slow
def test_rerun_with_another_config_refuses_stale_cells(rq1, capsys):
    assert cli("experiment", "rq1", "--out", rq1, "--timesteps", "65", "--seeds", "0,1") == 2
    assert "timesteps" in capsys.readouterr().err


@pytest.mark.slow
def test_report_command_rebuilds_from_finished_cells(rq1, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(rq1, out)
    shutil.rmtree(X.run_dir(out, "ppo-env", 1))
    for name in ("results.csv", "results.md", "report.html"):
        (out / name).unlink()
    shutil.rmtree(out / "figures")
    assert cli("report", out) == 0
    rows = read_csv(out / "results.csv")
    assert len(rows) == 5
    table = next(iter(md_tables((out / "results.md").read_text()).values()))
    ppo = next(b for b in table if b["cell"] == "ppo-env")
    assert ppo["runs"] == "1/2"
    assert point(ppo["eval return"]) == expected(
        [r["mean_env_reward"] for r in rows if r["cell"] == "ppo-env"])
    assert all((out / "figures" / f"{f}.png").is_file() for f in X.FIGURES)


@pytest.mark.skipif(CHROMIUM is None,
                    reason="no Chromium for the page check: apt-get install chromium")
@pytest.mark.slow
def test_report_page_loads_every_figure_and_video_in_a_browser(rq1, tmp_path):
    html = (rq1 / "report.html").read_text()
    media = len(re.findall(r"<(?:img|video)\b", html))
    assert media == len(X.FIGURES) + 3
    proc = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=5000", "--dump-dom",
         (rq1 / "report.html").resolve().as_uri()],
        capture_output=True, text=True, timeout=90, check=False)
    body = re.search(r"<body[^>]*>", proc.stdout)
    assert body, proc.stderr[-2000:]
    assert f'data-media="{media}"' in body.group(0), body.group(0)
    assert 'data-loaded="true"' in body.group(0), body.group(0)


@pytest.mark.slow
def test_video_command_writes_a_non_blank_gif(trained_run, tmp_path):
    from PIL import Image

    assert cli("video", trained_run, "--episodes", "1", "--seed", "7", "--out", tmp_path,
               "--format", "gif") == 0
    gif = tmp_path / f"{trained_run.name}-seed7.gif"
    with Image.open(gif) as im:
        assert im.n_frames > 10 and im.size[0] > im.size[1] > 50
        lo, hi = im.convert("L").getextrema()
        assert hi - lo > 50  # drawn road and cars, not an empty surface


@pytest.mark.slow
def test_ray_missing_names_the_install(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)
    assert cli("experiment", "rq1", "--executor", "ray") == 2
    assert "pip install" in capsys.readouterr().err


@pytest.mark.slow
def test_ray_executor_on_a_local_ray(tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is optional: pip install 'ray[default]'")
    grid = my_grid(tmp_path, [{"name": "llm", "label": "DQN, combined", "reward": "combined"}])
    # a new local cluster, not one a killed run left behind (Ray connects to that by default)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        out = tmp_path / "out"
        run_grid_cli(tmp_path, grid, "--out", out, "--executor", "ray")
        check_outputs(out, X.load_experiment(out), [0], videos=False)
    finally:
        ray.shutdown()


@pytest.mark.slow
def test_cells_option_runs_only_the_chosen_cells(tmp_path, capsys):
    """``--cells`` runs the matching cells; the report lists every cell; no match is an error."""
    grid = my_grid(tmp_path, [{"name": "env", "reward": "env", "backend": "none"},
                              {"name": "llm-a", "reward": "combined"},
                              {"name": "llm-b", "reward": "absolute"}])
    out = tmp_path / "out"
    run_grid_cli(tmp_path, grid, "--out", out, "--cells", "llm-*")
    assert sorted(p.name for p in (out / "cells").iterdir()) == ["llm-a__seed0", "llm-b__seed0"]
    assert "| env | 0/1 |" in (out / "results.md").read_text()
    assert cli("experiment", grid, "--out", out, "--cells", "nope") == 2
    assert "--cells nope matches no cell of mine; cells: env, llm-a, llm-b" in capsys.readouterr().err


LLAMA_MODEL = Path(__file__).parents[1] / "models" / "SmolLM2-135M-Instruct.Q4_1.gguf"


def _server_grid(tmp_path: Path) -> Path:
    # one answer per step (mode one) in every cell, so the cells share their cache rows
    cells = [{"name": "c1", "reward": {"name": "combined"}},
             {"name": "c2", "reward": {"name": "absolute"}},
             {"name": "c3", "reward": {"name": "combined", "weights": {"c": 2.0}}},
             {"name": "c4", "reward": {"name": "combined", "weights": {"a": 2.0}}}]
    grid = tmp_path / "served.yml"
    grid.write_text(yaml.safe_dump({
        "name": "served", "seeds": [0], "episodes": 1, "video": False,
        # highway-env trains: its first scenes differ step to step, so c1 meets no cached one
        "defaults": {"timesteps": 8, "env_config": {"duration": 4}, "sim": "highway-env",
                     "llm": {"backend": "llama", "prompt": "adapter-default", "budget": 1.0}},
        # learning_starts below the 8 steps: a DQN that never learns is refused
        "hyperparams": {**TINY, "dqn": {**TINY["dqn"], "learning_starts": 4}}, "cells": cells}))
    return grid


def _port_closed(url: str) -> bool:
    import socket
    from urllib.parse import urlparse

    u = urlparse(url)
    with socket.socket() as s:
        s.settimeout(1)
        return s.connect_ex((u.hostname, u.port)) != 0


@pytest.mark.skipif(not LLAMA_MODEL.exists() or importlib.util.find_spec("uvicorn") is None,
                    reason="needs the bundled model and the server extra")
@pytest.mark.slow
def test_one_llm_server_for_a_grid_loads_the_model_once_and_stops(tmp_path, capsys):
    """Four llama cells on --llm-server auto: one model load in the server's log, decisions
    of later cells answered by the shared cache, and the server gone afterwards."""
    out = tmp_path / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(tmp_path / "decisions.sqlite"))
        mp.delenv("OPENAI_API_KEY", raising=False)
        assert cli("experiment", _server_grid(tmp_path), "--out", out, "--llm-server", "auto") == 0
    said = capsys.readouterr().out
    url = re.search(r"llama cells ask (\S+)", said).group(1)
    log = (out / "llm-server.log").read_text(errors="replace")
    assert log.count("llama_model_loader: loaded meta data") == 1, log[-2000:]
    rows = read_csv(out / "results.csv")
    assert {r["backend"] for r in rows} == {"openai"} and len(rows) == 4
    cached = []
    for cell in ("c1", "c2", "c3", "c4"):
        eps = read_csv(out / "cells" / f"{cell}__seed0" / "episodes.csv")
        cached.append(sum(int(e["from_cache"]) for e in eps))
        summary = json.loads((out / "cells" / f"{cell}__seed0" / "summary.json").read_text())
        # llama-cpp-python's server takes the json_object schema form (None: all from cache)
        assert summary["llm_constraint"] in ("json_object", None) and summary["llm_failures"] == 0
        assert cell != "c1" or summary["llm_constraint"] == "json_object"
    assert cached[0] == 0 and all(n > 0 for n in cached[1:])  # same seed: same first scenes
    assert _port_closed(url)


@pytest.mark.skipif(not LLAMA_MODEL.exists() or importlib.util.find_spec("uvicorn") is None,
                    reason="needs the bundled model and the server extra")
@pytest.mark.slow
def test_the_llm_server_stops_when_a_cell_fails(tmp_path, capsys):
    from offline_llmrl.experiments import runner

    def train(cfg, run, **kw):  # c2 fails once the grid has started (its settings are good)
        if Path(run).name.startswith("c2__"):
            raise RuntimeError("the run broke")
        return real_train(cfg, run, **kw)

    real_train = runner.train
    out = tmp_path / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(tmp_path / "decisions.sqlite"))
        mp.delenv("OPENAI_API_KEY", raising=False)
        mp.setattr(runner, "train", train)
        code = cli("experiment", _server_grid(tmp_path), "--out", out,
                   "--llm-server", "auto", "--cells", "c1,c2")
    captured = capsys.readouterr()
    assert code == 1 and "1 of 2 runs failed; first: c2 seed 0" in captured.err
    url = re.search(r"llama cells ask (\S+)", captured.out).group(1)
    assert _port_closed(url)


@pytest.mark.slow
def test_llm_server_needs_a_llama_cell(tmp_path, capsys):
    grid = my_grid(tmp_path, [{"name": "env", "reward": "env", "backend": "none"}])
    assert cli("experiment", grid, "--out", tmp_path / "o", "--llm-server", "auto") == 2
    assert "grid mine has no llama cell to serve" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _ray_cli(*args: str, timeout: int = 180) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("ray")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=timeout,
                          env={k: v for k, v in os.environ.items()
                               if k != "RAY_ADDRESS"})


@pytest.mark.skipif(importlib.util.find_spec("ray") is None
                    or not Path(sys.executable).with_name("ray").exists(),
                    reason="Ray is optional: pip install 'ray[default]'")
@pytest.mark.slow
def test_ray_cluster_of_two_processes_brings_results_back(tmp_path):
    """``ray start --head`` plus a second ``ray start --address``: a tiny grid runs on the
    cluster, each run in a folder local to its task, and the runs and report land in the
    driver's output folder."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"127.0.0.1:{port}"
    head = _ray_cli("start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1",
                    "--num-cpus=1", "--include-dashboard=false", "--disable-usage-stats")
    try:
        assert head.returncode == 0, head.stderr[-2000:]
        worker = _ray_cli("start", f"--address={address}", "--node-ip-address=127.0.0.1",
                          "--num-cpus=1", "--disable-usage-stats")
        assert worker.returncode == 0, worker.stderr[-2000:]
        # the second node registers with the head within seconds; on a loaded machine, later
        import time

        deadline = time.monotonic() + 90
        while True:
            status = _ray_cli("status", f"--address={address}")
            if status.stdout.count("node_") >= 2 or time.monotonic() > deadline:
                break
            time.sleep(2)
        assert status.stdout.count("node_") >= 2, status.stdout
        grid = my_grid(tmp_path, [{"name": "env", "reward": "env", "backend": "none"},
                                  {"name": "llm", "reward": "combined"}])
        out = tmp_path / "out"
        run_grid_cli(tmp_path, grid, "--out", out, "--executor", "ray", "--address", address)
        rows = check_outputs(out, X.load_experiment(out), [0], videos=False)
        assert {r["cell"] for r in rows} == {"env", "llm"}
        for cell in ("env", "llm"):
            summary = json.loads((out / "cells" / f"{cell}__seed0" / "summary.json").read_text())
            # trained in the task's own folder, then brought back: no shared disk assumed
            assert "offline-llmrl-cell-" in summary["run"], summary["run"]
        # a rerun skips them: the driver's folder holds the finished runs
        run_grid_cli(tmp_path, grid, "--out", out, "--executor", "ray", "--address", address)
    finally:
        _ray_cli("stop", "--force")


def test_hyperparams_under_defaults_reach_every_cell():
    """``defaults: {hyperparams: ...}`` is kept under the grid's and the cell's own (it was
    dropped, and a tiny grid trained with DQN's default learning_starts)."""
    g = X.parse_grid({"name": "hp", "defaults": {"hyperparams": {"learning_starts": 16,
                                                                  "batch_size": 8}},
                      "hyperparams": {"batch_size": 4},
                      "cells": [{"name": "a", "reward": "env", "llm": {"backend": "none"}},
                                {"name": "b", "reward": "env", "llm": {"backend": "none"},
                                 "hyperparams": {"learning_starts": 32}}]}, "hp.yml")
    assert g.cells[0].config["hyperparams"] == {"learning_starts": 16, "batch_size": 4}
    assert g.cells[1].config["hyperparams"] == {"learning_starts": 32, "batch_size": 4}


def test_results_csv_gives_the_weights_a_run_trained_with():
    """A combined cell that names no weights trained at the shipped c = 3 (its summary records
    it), and one at c = 1 at 1: results.csv says so, not the class's own 1.0 for both. A run
    from before the shipped defaults (no record in its summary) trained at the paper's 1."""
    from offline_llmrl.experiments.report import collect_rows

    root = Path(__file__).resolve().parents[1] / "results" / "reported"
    rows = {}
    for grid, cell in (("scenarios", "merge-llm"), ("safety-screens", "dqn-llm"),
                       ("intersection-weights", "intersection-llm-aggressive-c1")):
        out = root / grid
        if not (out / "grid.yml").is_file():
            pytest.skip(f"{out} is not in this checkout")
        rows[cell] = next(r for r in collect_rows(X.load_experiment(out), out) if r["cell"] == cell)
    assert [rows["merge-llm"][f"weight_{k}"] for k in "abc"] == [1.0, 1.0, 3.0]
    assert rows["intersection-llm-aggressive-c1"]["weight_c"] == 1.0
    assert [rows["dqn-llm"][f"weight_{k}"] for k in "abc"] == [1.0, 1.0, 1.0]


def test_a_released_run_without_its_model_counts_as_done_and_a_killed_one_trains(tmp_path):
    """A release keeps every run's eval.json and summary.json but model.zip for a few seeds
    only: copied into a new grid's folder such a run is finished (the runner skips it), not
    trained again; without its summary (killed before the end) it trains."""
    from offline_llmrl.config import TrainConfig
    from offline_llmrl.experiments.runner import run_status
    from offline_llmrl.runs import RunFolder

    src = Path(__file__).resolve().parents[1] / "results/reported/scenarios/cells/merge-env__seed3"
    run = tmp_path / "merge-env__seed3"
    shutil.copytree(src, run)
    assert not (run / "model.zip").exists()
    cfg = TrainConfig.from_dict(RunFolder(run).saved_config())
    assert run_status(run, cfg, 50, 10000) == "done"
    assert run_status(run, cfg, 20, 10000) == "train"  # other episodes, no model to evaluate
    (run / "summary.json").unlink()
    assert run_status(run, cfg, 50, 10000) == "train"
