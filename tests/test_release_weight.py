"""What a release weighs: every run's results, model.zip for the 3 lowest seeds of a cell,
episodes.csv gzipped and still read; scripts/slim_release.py applies the same rule to grids
released before it."""

from __future__ import annotations

import csv
import gzip
import io
import json
import shutil
from pathlib import Path

import pytest
import yaml
from conftest import load_script

from offline_llmrl.config import RunError
from offline_llmrl.experiments.grid import load_experiment, run_dir
from offline_llmrl.experiments.release import plan_release, release
from offline_llmrl.experiments.report import _episodes, collect_rows
from offline_llmrl.runs import RunFolder

ROOT = Path(__file__).resolve().parents[1]
REPORTED = ROOT / "results" / "reported" / "defaults"
SOURCE = REPORTED / "cells" / "dqn-env__seed0"  # a released run whose model.zip is kept
SEEDS = [12, 0, 4, 10, 3]  # the 3 lowest are 0, 3, 4 (by name: 0, 10, 12)
pytestmark = pytest.mark.usefixtures("fewer_resamples")


def _episodes_csv() -> bytes:
    gz = SOURCE / "episodes.csv.gz"
    return gzip.decompress(gz.read_bytes()) if gz.is_file() else (SOURCE / "episodes.csv").read_bytes()


def _experiment(out: Path, seeds: list[int]) -> Path:
    """An experiment folder of one cell (the defaults grid's dqn-env) finished at ``seeds``:
    each run the released seed 0's files, its eval.json and episodes.csv marked with its seed."""
    if not (SOURCE / "model.zip").is_file():
        pytest.skip(f"{SOURCE} is not in this checkout")
    grid = yaml.safe_load((REPORTED / "grid.yml").read_text())
    grid.update(seeds=sorted(seeds), cells=[c for c in grid["cells"] if c["name"] == "dqn-env"],
                figures=[], reference=None)
    out.mkdir(parents=True)
    (out / "grid.yml").write_text(yaml.safe_dump(grid, sort_keys=False))
    rows = _episodes_csv().decode().splitlines(keepends=True)
    for seed in seeds:
        run = run_dir(out, "dqn-env", seed)
        run.mkdir(parents=True)
        for name in ("model.zip", "config.yml", "summary.json"):
            shutil.copy2(SOURCE / name, run / name)
        ev = json.loads((SOURCE / "eval.json").read_text())
        ev["seed"] = seed
        (run / "eval.json").write_text(json.dumps(ev))
        (run / "episodes.csv").write_text("".join(rows[:1 + 5 + seed]))  # 5 + seed episodes
    return out


def test_a_release_of_a_cell_with_5_seeds_keeps_3_models_and_every_runs_results(tmp_path):
    out = _experiment(tmp_path / "out", SEEDS)
    dest = tmp_path / "rel"
    stale = run_dir(dest, "dqn-env", 12)  # what a release before the rule left there
    stale.mkdir(parents=True)
    for name in ("model.zip", "episodes.csv"):
        (stale / name).write_bytes(b"old")
    rel = release(out, dest, max_mb=0, log=lambda _: None)
    assert rel.runs == 5
    for seed in SEEDS:
        src, run = run_dir(out, "dqn-env", seed), run_dir(dest, "dqn-env", seed)
        kept = sorted(p.name for p in run.iterdir())
        models = ["model.zip"] if seed in (0, 3, 4) else []
        assert kept == sorted(["config.yml", "episodes.csv.gz", "eval.json", "summary.json",
                               *models]), seed
        assert json.loads((run / "eval.json").read_text())["seed"] == seed
        assert gzip.decompress((run / "episodes.csv.gz").read_bytes()) == (
            src / "episodes.csv").read_bytes()
        assert RunFolder(run).episode_rows() == RunFolder(src).episode_rows()
        assert len(RunFolder(run).episode_rows()) == 5 + seed
        assert _episodes(run) == _episodes(src) and _episodes(run)[0]
    assert sum(1 for _ in dest.rglob("model.zip")) == 3
    with pytest.raises(RunError, match="a released run without its model.zip"):
        RunFolder(run_dir(dest, "dqn-env", 10)).require()  # `evaluate` says why, in one line
    # the report covers the five runs, the two without a model too
    grid = load_experiment(dest)
    assert sorted(r["seed"] for r in collect_rows(grid, dest)) == sorted(SEEDS)
    with (dest / "results.csv").open() as fh:
        assert sorted(int(r["seed"]) for r in csv.DictReader(fh)) == sorted(SEEDS)
    # the same bytes again: a release made twice is the same release
    before = {p: p.read_bytes() for p in dest.rglob("cells/*/*")}
    release(out, dest, max_mb=0, log=lambda _: None)
    assert {p: p.read_bytes() for p in dest.rglob("cells/*/*")} == before


def test_runs_copied_in_from_an_earlier_release_are_released_and_models_come_from_those_with_one(
        tmp_path):
    # a grid whose reference cell is an earlier grid's released runs, copied in: seeds 0 and 1
    # have no model.zip and their episodes gzipped; the runner skips them, the release keeps them
    out = _experiment(tmp_path / "out", [0, 1, 2, 3, 4])
    for seed in (0, 1):
        run = run_dir(out, "dqn-env", seed)
        (run / "model.zip").unlink()
        plain = run / "episodes.csv"
        (run / "episodes.csv.gz").write_bytes(gzip.compress(plain.read_bytes(), mtime=0))
        plain.unlink()
    dest = tmp_path / "rel"
    rel = release(out, dest, max_mb=0, log=lambda _: None)
    assert rel.runs == 5
    for seed in range(5):
        src, run = run_dir(out, "dqn-env", seed), run_dir(dest, "dqn-env", seed)
        assert json.loads((run / "eval.json").read_text())["seed"] == seed
        assert (run / "model.zip").is_file() == (seed >= 2), seed
        assert RunFolder(run).episode_rows() == RunFolder(src).episode_rows()
        assert len(RunFolder(run).episode_rows()) == 5 + seed
    with (dest / "results.csv").open() as fh:
        assert sorted(int(r["seed"]) for r in csv.DictReader(fh)) == [0, 1, 2, 3, 4]


def test_the_release_size_counts_the_kept_files_only(tmp_path):
    out = _experiment(tmp_path / "out", SEEDS)
    rel = plan_release(out, tmp_path / "rel")
    sizes = rel.by_file()
    assert sizes["model.zip"] == 3 * (SOURCE / "model.zip").stat().st_size
    assert "episodes.csv" not in sizes
    plain = sum((run_dir(out, "dqn-env", s) / "episodes.csv").stat().st_size for s in SEEDS)
    assert 0 < sizes["episodes.csv.gz"] < plain / 2


def _slim_script():
    mod = load_script("slim_release")
    return mod


def test_slim_release_applies_the_rule_to_a_grid_released_before_it(tmp_path, capsys):
    grid = _experiment(tmp_path / "old", SEEDS)  # released before the rule: every file kept
    rows = collect_rows(load_experiment(grid), grid)
    curves = {s: _episodes(run_dir(grid, "dqn-env", s)) for s in SEEDS}
    slim = _slim_script()
    assert slim.main([str(grid), str(tmp_path)]) == 0  # tmp_path: no grid.yml, skipped
    out = capsys.readouterr().out
    assert f"{grid}: 5 runs, 2 model.zip removed, 5 episodes.csv gzipped" in out
    assert str(tmp_path) + ":" not in out
    assert sorted(int(p.parent.name.rsplit("seed", 1)[1]) for p in grid.rglob("model.zip")) == [
        0, 3, 4]
    assert not list(grid.rglob("episodes.csv")) and len(list(grid.rglob("episodes.csv.gz"))) == 5
    assert collect_rows(load_experiment(grid), grid) == rows
    assert {s: _episodes(run_dir(grid, "dqn-env", s)) for s in SEEDS} == curves
    files = {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()}
    assert slim.main([str(grid)]) == 0  # again: nothing left to do
    assert "0 model.zip removed, 0 episodes.csv gzipped" in capsys.readouterr().out
    assert {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()} == files


def test_slim_release_names_a_folder_that_is_no_released_grid(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        _slim_script().main([str(tmp_path)])
    assert e.value.code == 2
    assert "is a released grid (grid.yml and cells/)" in capsys.readouterr().err


def test_episode_ends_reads_a_released_episodes_csv_gz(tmp_path):
    ends = load_script("episode_ends")
    data = _episodes_csv()
    plain, packed = tmp_path / "plain" / "cells", tmp_path / "packed" / "cells"
    (plain / "c__seed0").mkdir(parents=True)
    (packed / "c__seed0").mkdir(parents=True)
    (plain / "c__seed0" / "episodes.csv").write_bytes(data)
    (packed / "c__seed0" / "episodes.csv.gz").write_bytes(gzip.compress(data))
    tables = []
    for root in (plain.parent, packed.parent):
        assert ends.main([str(root), "--cells", "c", "--json", str(root / "t.json")]) == 0
        tables.append(json.loads((root / "t.json").read_text()))
    rows = list(csv.DictReader(io.StringIO(data.decode())))
    assert tables[0] == tables[1] and sum(
        v["episodes"] for k, v in tables[1]["c"].items() if k != "runs") == len(rows)
