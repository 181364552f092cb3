"""A grid with one bad cell is refused whole, in one line naming the cell, exit 2, before any
run starts: no experiment folder, no run folder, nothing trained."""

from __future__ import annotations

import pytest
import yaml
from conftest import cli

from offline_llmrl.experiments import grid as X
from offline_llmrl.fastsim import envpool_available

TINY = {"dqn": {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500},
        "ppo": {"policy_kwargs": {"net_arch": [8]}, "n_steps": 16, "batch_size": 8, "n_epochs": 1}}


def _grid(tmp_path, bad: dict, defaults: dict | None = None):
    """A grid of two good cells (PPO first, as rq1 trains it before its DQN cells) and ``bad``."""
    path = tmp_path / "grid.yml"
    path.write_text(yaml.safe_dump({
        "name": "checks", "seeds": [0], "episodes": 1, "video": False,
        "defaults": {"timesteps": 40, "sim": "highway-env", "env_config": {"duration": 4},
                     "llm": {"backend": "rules"}, **(defaults or {})},
        "hyperparams": TINY,
        "cells": [{"name": "ppo-env", "algo": "ppo", "reward": {"name": "env"},
                   "llm": {"backend": "none"}},
                  {"name": "dqn-env", "algo": "dqn", "reward": {"name": "env"},
                   "llm": {"backend": "none"}},
                  {"name": "bad-cell", **bad}]}))
    return path


def _refused(capsys, out, *args) -> str:
    assert cli("experiment", *args, "--out", out) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    assert not out.exists()  # no grid.yml, no run folder: nothing ran
    return lines[0]


BAD_CELLS = [
    ({"algo": "dqn", "env_config": {"duration": 4, "policy_frequency": 10}},
     "policy_frequency=10 is above simulation_frequency=5"),
    ({"algo": "dqn", "env_config": {"initial_lane_id": 7}}, "initial_lane_id=7 is past the last lane"),
    ({"algo": "dqn", "env_config": {"observation": {"type": "Kinematics", "vehicles_count": 10**9}}},
     "observation.vehicles_count=1000000000 is not allowed"),
    ({"algo": "dqn", "hyperparams": {"batch_size": 0}}, "batch_size=0 is not allowed"),
    ({"algo": "ppo", "hyperparams": {"learning_rate": "fast"}}, "learning_rate='fast'"),
    ({"algo": "ppo", "hyperparams": {"n_steps": 1, "batch_size": 1}}, "batch_size=1"),
    ({"algo": "ppo", "hyperparams": {"buffer_size": 100}}, "PPO takes no 'buffer_size'"),
    ({"algo": "dqn", "hyperparams": {"learning_starts": 40}},
     "learning_starts=40 is not below --timesteps 40"),
]


@pytest.mark.parametrize(("bad", "words"), BAD_CELLS, ids=[w for _, w in BAD_CELLS])
def test_a_grid_with_one_bad_cell_is_refused_naming_the_cell(tmp_path, capsys, bad, words):
    line = _refused(capsys, tmp_path / "out", _grid(tmp_path, bad))
    assert "cell bad-cell: " in line and words in line, line
    assert "ppo-env" not in line and "dqn-env" not in line  # the good cells are not blamed


@pytest.mark.skipif(not envpool_available(), reason="EnvPool is not installed")
def test_a_cell_envpool_cannot_train_is_refused_under_sim_envpool(tmp_path, capsys):
    """The same check on the simulator --sim names: a setting only EnvPool's port refuses is
    fine on highway-env and names the cell under --sim envpool."""
    bad = {"algo": "dqn", "env_config": {"duration": 4, "other_vehicles_type":
                                          "highway_env.vehicle.behavior.AggressiveVehicle"}}
    path = _grid(tmp_path, bad)
    X.validate(X.load_grid(path))  # highway-env takes it
    line = _refused(capsys, tmp_path / "out", path, "--sim", "envpool")
    assert "cell bad-cell: EnvPool's highway-fast-v0 has no setting 'other_vehicles_type'" in line


def test_timesteps_at_the_dqn_cells_learning_starts_refuse_the_grid_before_ppo_trains(tmp_path,
                                                                                        capsys):
    """rq1's case: --timesteps at a DQN cell's learning_starts (200 in configs/dqn.yml) used to
    train the PPO cells, then fail each DQN run; now the grid is refused at once, naming the
    first DQN cell."""
    line = _refused(capsys, tmp_path / "rq1", "rq1", "--timesteps", "200", "--episodes", "1",
                    "--seeds", "0", "--no-video")
    assert "rq1.yml: cell dqn-env: hyperparams: learning_starts=200 is not below --timesteps 200" \
        in line, line


def test_a_good_grid_passes_the_check():
    grid = X.parse_grid(yaml.safe_load(_grid_text()), "good.yml")
    X.validate(grid)
    X.validate(X.override(grid, timesteps=500))  # rq1's DQN cells learn from step 200
    with pytest.raises(X.ExperimentError, match="cell dqn-env: hyperparams: learning_starts=200"):
        X.validate(X.override(grid, timesteps=200))


def _grid_text() -> str:
    return yaml.safe_dump({"name": "good", "seeds": [0], "episodes": 1, "video": False,
                           "defaults": {"timesteps": 300, "sim": "highway-env"},
                           "cells": [{"name": "ppo-env", "algo": "ppo", "reward": {"name": "env"},
                                      "llm": {"backend": "none"}},
                                     {"name": "dqn-env", "algo": "dqn", "reward": {"name": "env"},
                                      "llm": {"backend": "none"}}]})
