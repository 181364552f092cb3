"""scripts/screens.py on synthetic runs whose answer is known: a cell that crashes far less
than the env DQN meets the collision target, one that does not misses it by what it says."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("screens", ROOT / "scripts" / "screens.py")
screens = importlib.util.module_from_spec(spec)
spec.loader.exec_module(screens)


def _run(rng, crash: float, ret: float, lanes: float) -> dict:
    eps = [{"seed": 10_000 + i, "crashed": bool(rng.random() < crash),
            "lane_changes": int(rng.poisson(lanes)), "return": float(rng.normal(ret, 2.0))}
           for i in range(50)]
    return {"episodes": 50, "eval_seed": 10_000, "per_episode": eps,
            "mean_env_reward": float(np.mean([e["return"] for e in eps]))}


def _grid(root: Path, want: dict, seeds: range, rng, spec: dict | None = None) -> Path:
    """A grid folder whose cells' runs crash, return and change lanes as ``want`` says;
    ``spec``: its grid.yml (default: those cells, the first the reference)."""
    (root / "cells").mkdir(parents=True)
    spec = spec or {"name": root.name, "reference": next(iter(want)),
                    "cells": [{"name": c} for c in want]}
    (root / "grid.yml").write_text(yaml.safe_dump(spec))
    for cell, figures in want.items():
        for seed in seeds:
            d = root / "cells" / f"{cell}__seed{seed}"
            d.mkdir()
            (d / "eval.json").write_text(json.dumps(_run(rng, *figures)))
    return root


def test_targets_from_a_synthetic_screen(tmp_path):
    rng = np.random.default_rng(3)
    spec = {"name": "s", "reference": "dqn-env", "cells": [
        {"name": "dqn-env", "label": "env DQN"}, {"name": "ppo-env", "label": "env PPO"},
        {"name": "safe", "label": "safe"}, {"name": "risky", "label": "risky"},
        {"name": "empty", "label": "never run"}]}
    want = {"dqn-env": (0.6, 18.0, 5.0), "ppo-env": (0.25, 20.0, 1.0),
            "safe": (0.02, 22.0, 1.0), "risky": (0.5, 18.5, 5.0)}
    _grid(tmp_path, want, range(5), rng, spec)
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ")
            for line in screens.screens(tmp_path, reps=400) if line.startswith("| ") and "`" in line}
    safe, risky = rows["safe (`safe`)"], rows["risky (`risky`)"]
    assert safe[1] == "5" and safe[-3] == "met"
    assert safe[-2].startswith("met: 1.2")  # 22 against 18
    assert safe[-1].startswith("met: 0.2")  # 1 lane change against 5
    assert risky[-3].startswith("missed: 0.")
    assert "not below the env DQN's" in risky[-3] and "above PPO-env's" in risky[-3]
    assert risky[-2].startswith("missed: 1.0") and risky[-1].startswith("missed: 1.0")
    # the difference from the env DQN has an interval, and excludes zero for the safe cell
    low, high = (float(x) for x in safe[3].split("[")[1].rstrip("]").split(","))
    assert high < 0 and low > -0.8
    assert rows["env DQN (`dqn-env`)"][-1].rstrip(" |") == "baseline"
    assert rows["never run (`empty`)"][1] == "0"


def test_a_grid_without_env_cells_is_measured_against_another_grids_on_its_seeds(tmp_path):
    """--baselines: the other grid's dqn-env and ppo-env on the same training seeds (its runs on
    other seeds left out) are the reference rows; a grid that lacks a seed is refused."""
    rng = np.random.default_rng(5)
    base = _grid(tmp_path / "defaults", {"dqn-env": (0.6, 18.0, 5.0), "ppo-env": (0.25, 20.0, 1.0)},
                 range(6), rng)
    grid = _grid(tmp_path / "starts", {"a": (0.02, 22.0, 1.0), "b": (0.5, 18.0, 5.0)}, range(5), rng)
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ")
            for line in screens.screens(grid, reps=400, baselines=base)
            if line.startswith("| ") and "`" in line}
    assert list(rows)[:2] == ["dqn-env, from defaults (`dqn-env`)", "ppo-env, from defaults (`ppo-env`)"]
    assert rows["dqn-env, from defaults (`dqn-env`)"][1] == "5"  # seed 5 is not the grid's
    assert rows["a (`a`)"][-3] == "met" and rows["b (`b`)"][-3].startswith("missed")
    high = float(rows["a (`a`)"][3].split(",")[1].rstrip("]"))
    assert high < 0  # measured against the env DQN, not against the grid's own reference
    short = _grid(tmp_path / "short", {"dqn-env": (0.6, 18.0, 5.0)}, range(3), rng)
    with pytest.raises(SystemExit, match="lacks training seeds 3, 4"):
        screens.screens(grid, reps=100, baselines=short)
