"""scripts/episode_ends.py: training episodes sorted by how they ended (a crash, the time
limit, or the env's goal before it), with the return each was paid."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from conftest import load_script

episode_ends = load_script("episode_ends")

FIELDS = ["episode", "timesteps", "env_return", "shaped_return", "length", "collision"]


def _run(folder: Path, rows: list[tuple[int, float, float, int]]) -> None:
    folder.mkdir(parents=True)
    with (folder / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(FIELDS)
        t = 0
        for i, (length, env, shaped, crash) in enumerate(rows, 1):
            t += length
            w.writerow([i, t, env, shaped, length, crash])


def test_episodes_are_sorted_by_how_they_ended(tmp_path):
    cells = tmp_path / "cells"
    # (length, env return, shaped return, collision); 13 steps is the longest: the time limit
    _run(cells / "a__seed0", [(13, 1.0, 9.0, 0), (9, 8.0, 7.0, 0), (5, -2.0, 4.0, 1)])
    _run(cells / "a__seed1", [(13, 2.0, 10.0, 0), (11, 6.0, 8.0, 0), (13, -3.0, 5.0, 1)])
    out = tmp_path / "ends.json"
    assert episode_ends.main([str(tmp_path), "--cells", "a", "--json", str(out)]) == 0
    table = json.loads(out.read_text())["a"]
    assert table["runs"] == 2
    # a crash on the last step is a crash, not the time limit
    assert table["crash"] == {"episodes": 2, "length": 9.0, "env_return": -2.5,
                              "trained_return": 4.5}
    assert table["time limit"] == {"episodes": 2, "length": 13.0, "env_return": 1.5,
                                   "trained_return": 9.5}
    assert table["goal"] == {"episodes": 2, "length": 10.0, "env_return": 7.0,
                             "trained_return": 7.5}


def test_a_cell_the_grid_has_not_run_is_named(tmp_path, capsys):
    (tmp_path / "cells").mkdir()
    with pytest.raises(SystemExit) as e:
        episode_ends.main([str(tmp_path), "--cells", "missing"])
    assert e.value.code == 2
    assert "no missing__seed<n>/episodes.csv" in capsys.readouterr().err
