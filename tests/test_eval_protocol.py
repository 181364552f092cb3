"""The evaluation protocol on tiny runs: held-out seeds, every episode kept, rliable intervals,
the reference cell, and a grid released without its replay buffers."""

from __future__ import annotations

import csv
import inspect
import json
import math
import shutil
import statistics
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import cli

from offline_llmrl import evaluation as EV
from offline_llmrl.env import make_raw_env
from offline_llmrl.experiments import grid as X
from offline_llmrl.experiments import stats
from offline_llmrl.experiments.release import GZIPPED, RELEASE_FILES, release
from offline_llmrl.experiments.runner import run_grid, run_status
from offline_llmrl.runs import RunFolder

TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 16, "buffer_size": 500,
        "batch_size": 8}
EPISODES = 3
SEEDS = [0, 1]
EPISODE_FIELDS = {"seed", "return", "crashed", "length", "lane_changes", "mean_speed",
                  "mean_time_headway", "share_headway_under_1s", "rules_agreement"}


FULL_REPS = stats.REPS


pytestmark = pytest.mark.usefixtures("fewer_resamples")



def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def tiny_grid(**top) -> X.Grid:
    return X.parse_grid({
        "name": "protocol", "seeds": SEEDS, "episodes": EPISODES, "video": False,
        "defaults": {"timesteps": 120, "env_config": {"duration": 8}, "hyperparams": TINY},
        "cells": [{"name": "dqn-env", "label": "DQN, env", "reward": {"name": "env"},
                   "llm": {"backend": "none"}},
                  {"name": "combined", "label": "DQN, combined (rules)",
                   "reward": {"name": "combined"}, "llm": {"backend": "rules"}}],
        **top}, "protocol.yml")


@pytest.fixture(scope="module")
def grid_out(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("protocol")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(root / "decisions.sqlite"))
        result = run_grid(tiny_grid(), root / "out", log=lambda _: None)
    assert not result.failures
    return root / "out"


@pytest.mark.slow
def test_defaults_are_fifty_episodes_from_the_held_out_seed(monkeypatch, trained_run, capsys):
    assert (EV.EVAL_EPISODES, EV.EVAL_SEED) == (50, 10_000)
    params = inspect.signature(EV.evaluate_run).parameters
    assert (params["episodes"].default, params["seed"].default) == (50, 10_000)
    g = X.parse_grid({"cells": [{"name": "a"}, {"name": "b"}]}, "bare.yml")
    assert (g.episodes, g.eval_seed, g.reference_cell.name) == (50, 10_000, "a")
    for name in X.grid_names():
        shipped = X.load_grid(name)
        assert (shipped.episodes, shipped.eval_seed) == (50, EV.EVAL_SEED), name
        names = {c.name for c in shipped.cells}
        # a grid's reference, or one per cell (the scenarios grid: each scenario's env cell)
        assert shipped.reference in names or all(c.reference in names for c in shipped.cells), name
        assert "intervals" in shipped.figures, name
        assert all(s < EV.EVAL_SEED for s in shipped.seeds), name
        for c in shipped.cells:  # a killed grid run trains again: no buffer to keep
            assert X.train_config(c, 0).save_replay_buffer is False

    calls = []

    def fake(run, episodes, seed):
        calls.append((episodes, seed))
        return {"episodes": episodes, "eval_seed": seed, "per_episode": []}

    monkeypatch.setattr(EV, "evaluate_run", fake)
    assert cli("evaluate", trained_run) == 0
    assert cli("evaluate", trained_run, "--episodes", "5", "--seed", "300") == 0
    assert calls == [(50, 10_000), (5, 300)]


@pytest.mark.slow
def test_training_seeds_in_the_evaluation_range_are_refused(trained_run, capsys):
    EV.check_held_out(0, 1, EV.EVAL_SEED, 50)
    EV.check_held_out(9_999, 1, EV.EVAL_SEED, 50)
    for seed, n_envs in ((10_000, 1), (10_049, 1), (9_999, 2)):
        with pytest.raises(EV.EvalError, match="10000-10049"):
            EV.check_held_out(seed, n_envs, EV.EVAL_SEED, 50)
    EV.check_held_out(10_050, 1, EV.EVAL_SEED, 50)
    with pytest.raises(X.ExperimentError, match="cell dqn-env: the evaluation seeds"):
        X.validate(X.override(tiny_grid(), seeds=[0, 10_001]))
    with pytest.raises(EV.EvalError, match="training seed 0"):
        EV.evaluate_run(trained_run, episodes=2, seed=0)
    capsys.readouterr()
    assert cli("evaluate", trained_run, "--seed", "0", "--episodes", "2") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: the evaluation seeds 0-1 include training seed 0") and "\n" not in err


@pytest.mark.slow
def test_eval_json_keeps_every_episode(grid_out):
    for c in ("dqn-env", "combined"):
        for s in SEEDS:
            ev = json.loads((X.run_dir(grid_out, c, s) / "eval.json").read_text())
            eps = ev["per_episode"]
            assert [e["seed"] for e in eps] == [10_000, 10_001, 10_002]
            assert ev["eval_seed"] == 10_000 and ev["eval_seeds"] == "10000-10002"
            assert all(set(e) == EPISODE_FIELDS for e in eps)
            # the summary is the records pooled (numpy here, not the code that wrote it)
            assert math.isclose(ev["mean_env_reward"], float(np.mean([e["return"] for e in eps])))
            assert math.isclose(ev["collision_rate"], float(np.mean([e["crashed"] for e in eps])))
            assert math.isclose(ev["lane_changes_per_episode"],
                                float(np.mean([e["lane_changes"] for e in eps])))
            assert math.isclose(ev["mean_episode_length"], float(np.mean([e["length"] for e in eps])))
            assert all(1 <= e["length"] <= 8 * 15 and e["mean_speed"] > 0 for e in eps)
    # and the records are the episodes the policy drives: replayed here by hand, step by step
    run = RunFolder(X.run_dir(grid_out, "combined", 1))
    cfg = run.load_config()
    policy, env = run.policy(cfg), make_raw_env(cfg.env_id, cfg.env_config)
    ev = run.evaluation()
    try:
        for rec in ev["per_episode"]:
            obs, _ = env.reset(seed=rec["seed"])
            total, n, done = 0.0, 0, False
            while not done:
                obs, r, term, trunc, _ = env.step(int(policy(obs)))
                total, n, done = total + float(r), n + 1, term or trunc
            assert (n, bool(env.unwrapped.vehicle.crashed)) == (rec["length"], rec["crashed"])
            assert math.isclose(total, rec["return"], rel_tol=1e-9), rec["seed"]
    finally:
        env.close()


@pytest.mark.slow
def test_results_csv_carries_env_and_seed_range_and_stats_csv_the_intervals(grid_out):
    rows = read_csv(grid_out / "results.csv")
    assert {"env_id", "eval_seed", "eval_seeds"} <= set(rows[0])
    assert {r["env_id"] for r in rows} == {"highway-fast-v0"}
    assert {r["eval_seeds"] for r in rows} == {"10000-10002"}
    st = {r["cell"]: r for r in read_csv(grid_out / "stats.csv")}
    assert set(st) == {"dqn-env", "combined"}
    for cell, r in st.items():
        mine = [float(x["mean_env_reward"]) for x in rows if x["cell"] == cell]
        assert math.isclose(float(r["return_mean"]), statistics.fmean(mine))
        crashes = [float(x["collision_rate"]) for x in rows if x["cell"] == cell]
        assert math.isclose(float(r["collision_rate"]), statistics.fmean(crashes))
        assert r["collision_episodes"] == str(EPISODES * len(SEEDS)) and r["runs"] == "2"
        # two runs a, b: the resampled means are a, (a+b)/2 and b (1/4, 1/2, 1/4), so the
        # 95 % interval of the mean is exactly [min, max]; the IQM of 2 runs trims nothing
        assert math.isclose(float(r["return_mean_low"]), min(mine), abs_tol=1e-9)
        assert math.isclose(float(r["return_mean_high"]), max(mine), abs_tol=1e-9)
        assert all(math.isclose(float(r[f"return_iqm{k}"]), float(r[f"return_mean{k}"]))
                   for k in ("", "_low", "_high"))
        # the collision interval holds the seeds' spread: the lower run's rate to the higher's
        assert float(r["collision_rate_low"]) <= min(crashes) + 1e-9
        assert float(r["collision_rate_high"]) >= max(crashes) - 1e-9
        assert set(stats_keys()) <= {k for k in r}
        assert r["reference"] == "dqn-env"
    # P(a run of combined returns more than a run of dqn-env), counted pair by pair
    mine = {c: [float(x["mean_env_reward"]) for x in rows if x["cell"] == c] for c in st}
    pairs = [(a > b) + 0.5 * (a == b) for a in mine["combined"] for b in mine["dqn-env"]]
    assert math.isclose(float(st["combined"]["prob_improvement"]), statistics.fmean(pairs))
    assert float(st["dqn-env"]["prob_improvement"]) == 0.5  # the reference against itself


def stats_keys() -> tuple[str, ...]:
    from offline_llmrl.experiments.report import STATS_ESTIMATES

    return STATS_ESTIMATES


@pytest.mark.slow
def test_tables_print_value_and_interval_with_the_reference_row(grid_out):
    md = (grid_out / "results.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| agent"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    assert {"eval return IQM", "eval return", "P(eval return > dqn-env)", "collision rate"} <= set(cols)
    ref = next(line for line in md.splitlines() if line.startswith("| DQN, env |"))
    cells = dict(zip(cols, (c.strip() for c in ref.strip("|").split("|")), strict=True))
    assert cells["P(eval return > dqn-env)"].startswith("0.500 [")
    # the table prints stats.csv's figures, value [low, high] to 3 digits
    st = {r["cell"]: r for r in read_csv(grid_out / "stats.csv")}["dqn-env"]
    for col, key in (("eval return IQM", "return_iqm"), ("eval return", "return_mean"),
                     ("collision rate", "collision_rate")):
        want = f"{float(st[key]):.3f} [{float(st[key + '_low']):.3f}, {float(st[key + '_high']):.3f}]"
        assert cells[col] == want, (col, cells[col], want)
    assert cells["eval return IQM"] == cells["eval return"]  # 2 runs: the IQM is the mean
    assert "IQM: with 2 run(s) a cell's IQM trims nothing and is the mean" in md
    assert "stratified bootstrap" in md and "10000-10002" in md
    html = (grid_out / "report.html").read_text()
    assert "P(eval return &gt; dqn-env)" in html and "figures/intervals.png" in html
    png = grid_out / "figures" / "intervals.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_intervals_contain_the_estimate_and_shrink_with_more_data(monkeypatch):
    monkeypatch.setattr(stats, "REPS", FULL_REPS)
    rng = np.random.RandomState(7)
    few, many = rng.normal(20, 3, size=5), rng.normal(20, 3, size=60)
    state = np.random.get_state()
    iqm_few, mean_few = stats.iqm_and_mean(few)
    iqm_many, mean_many = stats.iqm_and_mean(many)
    after = np.random.get_state()  # NumPy's global generator is the caller's again
    assert np.array_equal(state[1], after[1]) and state[2] == after[2]
    for iv, xs in ((mean_few, few), (mean_many, many)):
        assert math.isclose(iv.value, float(np.mean(xs))) and iv.n == len(xs)
        assert xs.min() < iv.low < iv.value < iv.high < xs.max()
    # 60 runs: the bootstrap interval of a mean is about +-1.96 standard errors
    se = float(np.std(many) / np.sqrt(len(many)))
    assert mean_many.width == pytest.approx(2 * 1.96 * se, rel=0.15)
    assert abs((mean_many.low + mean_many.high) / 2 - mean_many.value) < 0.25 * se
    assert iqm_many.value == pytest.approx(float(np.mean(np.sort(many)[15:45])))
    assert mean_many.width < mean_few.width / 2 and iqm_many.width < iqm_few.width
    assert stats.mean(few) == mean_few  # the same resamples each time: a report rebuilds alike

    crashes = lambda runs, eps: (rng.rand(runs, eps) < 0.3).astype(float)  # noqa: E731
    small, large = stats.rate(crashes(3, 5)), stats.rate(crashes(5, 100))
    assert large.width < small.width / 2 and large.n == 500
    one = crashes(1, 200)
    one_run = stats.rate(one)  # one seed: still an interval over its episodes, the binomial's
    p = float(one.mean())
    assert one_run.width == pytest.approx(2 * 1.96 * math.sqrt(p * (1 - p) / 200), rel=0.15)
    # no crash in 20 episodes: the exact upper bound, never an interval of no width
    none = stats.rate([[0.0] * 10, [0.0] * 10])
    assert (none.value, none.low) == (0.0, 0.0) and none.high == pytest.approx(1 - 0.025 ** (1 / 20))

    same = stats.probability_of_improvement(few, few)
    assert same.value == 0.5 and same.low < 0.5 < same.high
    # X ahead of Y in every run: P(improvement) is 1 in every resample, an interval of no
    # width that says nothing of the size; the verdict comes from the difference's interval
    better = stats.probability_of_improvement(few + 100, few)
    assert (better.value, better.low, better.high) == (1.0, 1.0, 1.0)
    diff = stats.compare_scores(few + 100, few, "higher")
    assert diff.verdict == "reproduced" and diff.difference.contains(100.0)
    assert diff.difference.low > 90 and diff.improvement == better
    assert stats.probability_of_improvement(few, []) is None and stats.mean([]) is None
    assert stats.format_interval(mean_few) == \
        f"{mean_few.value:.3f} [{mean_few.low:.3f}, {mean_few.high:.3f}]"
    assert stats.format_interval(stats.mean([2.0])) == "2.000"
    assert stats.format_interval(None) == "–"


def test_reference_key_names_a_cell():
    assert tiny_grid(reference="combined").reference_cell.name == "combined"
    with pytest.raises(X.ExperimentError, match="reference: no cell is named 'dqn'"):
        tiny_grid(reference="dqn")
    old = tiny_grid().to_dict()
    del old["reference"]  # grid.yml of an older version
    assert X.Grid.from_dict(old).reference_cell.name == "dqn-env"


def test_a_cell_is_compared_with_its_own_reference(tmp_path):
    """A grid of several pairs (a scenario's env DQN and its LLM-shaped one): each cell's
    P(improvement) is against its own ``reference:``, not the grid's first cell."""
    from offline_llmrl.experiments.report import Estimates, poi_header, references_note

    cells = [{"name": f"{s}-{k}", "reference": f"{s}-env", "env_id": env,
              "reward": {"name": "env"}, "llm": {"backend": "none"}}
             for s, env in (("merge", "merge-v0"), ("ring", "roundabout-v0")) for k in ("env", "llm")]
    g = X.parse_grid({"name": "pairs", "seeds": [0, 1], "cells": cells}, "pairs.yml")
    assert [g.reference_of(c.name).name for c in g.cells] == ["merge-env"] * 2 + ["ring-env"] * 2
    # ring-llm is ahead of its own env cell in every pair and behind merge-env in every pair
    returns = {"merge-env": [10.0, 11.0], "merge-llm": [9.0, 12.0], "ring-env": [1.0, 2.0],
               "ring-llm": [3.0, 4.0]}
    rows = [{"cell": c, "run": f"{c}/{i}", "mean_env_reward": r, "env_id": "x", "sim": "s",
             "eval_sim": "s", "eval_episodes": 50, "eval_seeds": "s"}
            for c, rs in returns.items() for i, r in enumerate(rs)]
    est = Estimates(g, tmp_path, rows)
    assert est.improvement("ring-llm").value == 1.0
    assert est.improvement("merge-llm").value == 0.5  # 9 < 10, 11; 12 > 10, 11
    assert est.stats_row(g.cells[3])["reference"] == "ring-env"
    assert poi_header(g) == "P(eval return > its reference)"
    assert "ring-llm with ring-env" in references_note(g)
    with pytest.raises(X.ExperimentError, match="cell ring-llm: reference: no cell is named 'ring'"):
        X.parse_grid({"cells": [*cells[:3], {**cells[3], "reference": "ring"}]}, "pairs.yml")
    old = g.to_dict()
    for c in old["cells"]:
        del c["reference"]  # a grid.yml written before cells had one: the grid's for all
    assert X.Grid.from_dict(old).one_reference
    assert poi_header(tiny_grid()) == "P(eval return > dqn-env)"


def test_where_a_reward_student_starts_counts_only_in_a_run_that_has_one(tmp_path):
    """A run folder written before a fresh reward student was the default says ``student:
    null``, which reads as the shipped student: an amortized cell that now asks for a fresh one
    refuses it, a cell with no reward student (the env reward, the rules backend) skips it."""
    from offline_llmrl.config import TrainConfig

    def folder(name: str, cfg: TrainConfig) -> Path:
        run = tmp_path / name
        run.mkdir()
        saved = cfg.to_dict()
        saved["llm"]["student"] = None
        (run / "config.yml").write_text(yaml.safe_dump(saved))
        (run / "model.zip").write_bytes(b"")
        return run

    for backend, reward, amortized in (("llama", "combined", True), ("none", "env", False),
                                       ("rules", "combined", False)):
        cfg = TrainConfig.from_dict({"reward": {"name": reward}, "llm": {"backend": backend,
                                                                        "student": "fresh"}})
        assert cfg.llm.amortized(cfg.reward.spec) == amortized
        run = folder(f"{backend}-{reward}", cfg)
        assert TrainConfig.from_dict(yaml.safe_load((run / "config.yml").read_text())
                                     ).llm.student == "shipped"
        if amortized:
            with pytest.raises(X.ExperimentError, match="llm.student='shipped'.*'fresh'"):
                run_status(run, cfg, EPISODES, 10_000)
            cfg.llm.student = "shipped"
        assert run_status(run, cfg, EPISODES, 10_000) == "train"  # no summary: from scratch


@pytest.mark.slow
def test_rerun_evaluates_again_when_the_protocol_changes(grid_out, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(grid_out, out)
    g = tiny_grid()
    run = X.run_dir(out, "combined", 0)
    cfg = X.train_config(g.cells[1], 0)
    assert run_status(run, cfg, EPISODES, 10_000) == "done"
    assert run_status(run, cfg, 50, 10_000) == "eval"
    assert run_status(run, cfg, EPISODES, 100) == "eval"
    cfg.save_replay_buffer = True  # kept or not, the same training
    assert run_status(run, cfg, EPISODES, 10_000) == "done"
    ev = json.loads((run / "eval.json").read_text())
    del ev["per_episode"]  # written before every episode was kept
    (run / "eval.json").write_text(json.dumps(ev))
    assert run_status(run, cfg, EPISODES, 10_000) == "eval"
    assert not list(out.rglob("replay_buffer.pkl"))


@pytest.mark.slow
def test_a_released_cell_reproduces_its_row_and_the_report_rebuilds(grid_out, tmp_path, capsys):
    dest = tmp_path / "reported" / "protocol"
    rel = release(grid_out, dest, log=lambda _: None)
    assert rel.runs == len(SEEDS) * 2 and rel.total_bytes is not None
    for c in ("dqn-env", "combined"):
        for s in SEEDS:
            names = {p.name for p in X.run_dir(dest, c, s).iterdir()}
            # two seeds a cell: each keeps its model.zip; episodes.csv goes gzipped
            assert names == {GZIPPED.get(n, n) for n in RELEASE_FILES}, names
    assert not [p for p in dest.rglob("*") if p.suffix == ".pkl" or p.name == "checkpoints"]
    assert sum(p.stat().st_size for p in dest.rglob("*") if p.is_file()) == rel.total_bytes

    # `evaluate` of a released cell with the grid's episodes and seed gives its eval.json again
    cell = X.run_dir(dest, "combined", 1)
    saved = json.loads((cell / "eval.json").read_text())
    capsys.readouterr()
    assert cli("evaluate", cell, "--episodes", EPISODES, "--json") == 0
    fresh = json.loads(capsys.readouterr().out)
    assert EV.compare_evaluations(saved, fresh) == []
    assert fresh["per_episode"] == saved["per_episode"]
    assert cli("evaluate", cell, "--check") == 0
    assert "matches" in capsys.readouterr().out
    saved["per_episode"][0]["return"] += 1.0
    (cell / "eval.json").write_text(json.dumps(saved))
    assert cli("evaluate", cell, "--check") == 1
    assert "episode 0 return" in capsys.readouterr().err
    # an eval.json of an older format (no headway figures): checks nothing of them, so fails
    older = json.loads((X.run_dir(grid_out, "combined", 1) / "eval.json").read_text())
    del older["mean_time_headway"], older["share_headway_under_1s"]
    for e in older["per_episode"]:
        del e["mean_time_headway"]
    (cell / "eval.json").write_text(json.dumps(older))
    assert cli("evaluate", cell, "--check") == 1
    err = capsys.readouterr().err.strip()
    assert "an eval.json of an older format: it lacks mean_time_headway, " \
        "share_headway_under_1s, per_episode.mean_time_headway" in err and "\n" not in err

    # `report` on the release rebuilds the tables from the released folders alone
    (cell / "eval.json").write_text((X.run_dir(grid_out, "combined", 1) / "eval.json").read_text())
    for name in ("results.csv", "stats.csv", "results.md"):
        (dest / name).unlink()
    assert cli("report", dest, "--no-video") == 0
    assert read_csv(dest / "results.csv") == read_csv(grid_out / "results.csv")
    assert read_csv(dest / "stats.csv") == read_csv(grid_out / "stats.csv")
    assert (dest / "results.md").read_text() == (grid_out / "results.md").read_text()

    assert cli("release", grid_out, tmp_path / "small", "--max-mb", "0.001") == 2
    assert "over --max-mb" in capsys.readouterr().err and not (tmp_path / "small").exists()
    assert cli("release", grid_out, tmp_path / "dry", "--dry-run") == 0
    assert "would release 4 runs" in capsys.readouterr().out and not (tmp_path / "dry").exists()


@pytest.mark.slow
def test_a_policy_only_release_is_smaller_and_reproduces_its_row(grid_out, tmp_path, capsys):
    """``release --policy-only``: each model.zip without its optimizer's state and with DQN's
    target network stored as its online one, every other entry byte for byte, and
    ``evaluate --check`` still reproduces the run's eval.json."""
    import io
    import zipfile

    import torch

    full = release(grid_out, tmp_path / "full", log=lambda _: None)
    assert cli("release", grid_out, tmp_path / "lean", "--policy-only") == 0
    capsys.readouterr()
    for c in ("dqn-env", "combined"):
        for s in SEEDS:
            src, lean = X.run_dir(grid_out, c, s) / "model.zip", X.run_dir(tmp_path / "lean", c, s)
            assert (lean / "model.zip").stat().st_size < src.stat().st_size
            with zipfile.ZipFile(src) as a, zipfile.ZipFile(lean / "model.zip") as b:
                assert a.namelist() == b.namelist()
                # Adam's two moments per weight were the optimizer file's bulk (a released
                # 20k agent: a 1.79 MB PPO zip becomes 0.61 MB, a 1.21 MB DQN zip 0.32 MB)
                was, now = (z.getinfo("policy.optimizer.pth").file_size for z in (a, b))
                assert now < 0.5 * was, (was, now)
                assert all(a.read(n) == b.read(n) for n in a.namelist()
                           if n not in ("policy.optimizer.pth", "policy.pth"))
                state = torch.load(io.BytesIO(b.read("policy.optimizer.pth")), weights_only=True)
                assert state["state"] == {} and state["param_groups"]
                # DQN's target network is stored as its online network: written once, so the
                # policy file halves; the online weights, which act, are the trained ones
                was_p, now_p = (torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
                                for z in (a, b))
                assert was_p.keys() == now_p.keys()
                online = [k for k in was_p if k.startswith("q_net.")]
                assert online and all(torch.equal(was_p[k], now_p[k]) for k in online)
                assert any(not torch.equal(was_p[k], was_p["q_net_target." + k[6:]])
                           for k in online)  # trained: the two differed before
                assert all(torch.equal(now_p["q_net_target." + k[6:]], now_p[k])
                           for k in online)
                size = [z.getinfo("policy.pth").file_size for z in (a, b)]
                target = sum(v.numel() * v.element_size() for k, v in was_p.items()
                             if k.startswith("q_net_target."))
                assert size[0] - size[1] >= 0.9 * target, (size, target)
    assert full.runs == len(SEEDS) * 2
    cell = X.run_dir(tmp_path / "lean", "combined", 1)
    assert cli("evaluate", cell, "--check") == 0
    assert "matches" in capsys.readouterr().out
