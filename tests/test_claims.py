"""scripts/claims.py on synthetic runs whose answer is known: no difference is called not
reproduced, a real one is found, and a cell whose runs mix protocols is refused."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("claims", ROOT / "scripts" / "claims.py")
claims = importlib.util.module_from_spec(spec)
spec.loader.exec_module(claims)

EPISODES, SEED = 50, 10_000
GRIDS = 200
REPS = 400  # bootstrap resamples per verdict here (2000 in CLAIMS.md): 200 grids stay fast


def run(rng: np.random.Generator, crash: float, ret: float, episodes: int = EPISODES,
        seed: int = SEED) -> dict:
    """One run's eval.json: its own crash probability around ``crash`` (the seeds differ,
    sd 0.1) and its own mean return around ``ret`` (sd 1.5)."""
    p = float(np.clip(rng.normal(crash, 0.1), 0.0, 1.0))
    mu = rng.normal(ret, 1.5)
    eps = [{"seed": seed + i, "crashed": bool(rng.random() < p),
            "lane_changes": int(rng.poisson(4)), "return": float(rng.normal(mu, 3.0))}
           for i in range(episodes)]
    return {"episodes": episodes, "eval_seed": seed,
            "mean_env_reward": float(np.mean([e["return"] for e in eps])), "per_episode": eps}


def cell(rng, name: str, seeds: int, crash: float, ret: float) -> dict[str, dict]:
    return {f"{name}__seed{s}": run(rng, crash, ret) for s in range(seeds)}


def verdicts(seeds: int, crash: tuple[float, float], ret: tuple[float, float], seed: int):
    """The return and collision verdicts of ``GRIDS`` synthetic grids (X against Y)."""
    rng = np.random.default_rng(seed)
    out = {"return": [], "collision": []}
    for _ in range(GRIDS):
        x = cell(rng, "x", seeds, crash[0], ret[0])
        y = cell(rng, "y", seeds, crash[1], ret[1])
        out["return"].append(claims.compare(x, y, None, "higher", REPS).verdict)
        out["collision"].append(claims.compare(x, y, "crashed", "lower", REPS).verdict)
    return out


def share(vs: list[str], start: str) -> float:
    return sum(v.startswith(start) for v in vs) / len(vs)


@pytest.mark.slow
def test_two_cells_from_one_distribution_are_not_reproduced():
    """10 seeds each, the same crash rate and return: at least 95 % of 200 grids say *not
    reproduced* (neither reproduced nor reversed) for the return and for the collision rate."""
    got = verdicts(10, (0.4, 0.4), (20.0, 20.0), seed=1)
    for claim, vs in got.items():
        assert share(vs, "not reproduced") >= 0.95, (claim, share(vs, "reproduced"),
                                                     share(vs, "reversed"))


@pytest.mark.slow
def test_a_real_difference_in_collision_rate_is_found_at_ten_seeds():
    """X crashes 0.2 less often than Y (0.3 against 0.5): most of 200 grids of 10 seeds call the
    claim reproduced, none reversed."""
    got = verdicts(10, (0.3, 0.5), (20.0, 20.0), seed=2)["collision"]
    assert share(got, "reproduced") >= 0.75, share(got, "reproduced")
    assert share(got, "reversed") == 0


def test_a_cell_mixing_protocols_is_refused_naming_its_runs():
    rng = np.random.default_rng(0)
    x = cell(rng, "x", 3, 0.3, 20.0)
    y = cell(rng, "y", 3, 0.3, 20.0)
    x["x__seed1"] = run(rng, 0.3, 20.0, episodes=5)  # evaluated the paper's way
    with pytest.raises(claims.StatsError, match=r"x__seed1: 5 episodes from seed 10000"):
        claims.compare(x, y, "crashed", "lower", REPS)
    x["x__seed1"] = run(rng, 0.3, 20.0, seed=100)
    with pytest.raises(claims.StatsError, match=r"x__seed1: 50 episodes from seed 100\b"):
        claims.compare(x, y, None, "higher", REPS)
    # each cell alike, but not the cells together
    z = {f"z__seed{s}": run(rng, 0.3, 20.0, seed=20_000) for s in range(3)}
    with pytest.raises(claims.StatsError, match="the cells compared mixes"):
        claims.compare(y, z, None, "higher", REPS)


def _grid(root: Path, cells: dict[str, dict[str, dict]]) -> Path:
    (root / "cells").mkdir(parents=True)
    (root / "grid.yml").write_text("title: synthetic\n")
    for runs in cells.values():
        for name, ev in runs.items():
            (root / "cells" / name).mkdir()
            (root / "cells" / name / "eval.json").write_text(json.dumps(ev))
    return root


def test_claims_md_from_a_synthetic_grid(tmp_path, capsys):
    rng = np.random.default_rng(5)
    cells = {"dqn-env": cell(rng, "dqn-env", 3, 0.6, 18.0),
             "dqn-llm": cell(rng, "dqn-llm", 3, 0.1, 24.0),
             "ppo-env": cell(rng, "ppo-env", 3, 0.3, 20.0),
             "ppo-llm": cell(rng, "ppo-llm", 3, 0.3, 20.0)}
    for ev in cells["ppo-llm"].values():  # trained on another simulator
        ev["sim"] = "envpool"
    grid = _grid(tmp_path / "g", cells)
    crashes = {c: np.mean([[e["crashed"] for e in ev["per_episode"]] for ev in runs.values()])
               for c, runs in cells.items()}
    out = tmp_path / "CLAIMS.md"
    assert claims.main(["--rq1", str(grid), "--out", str(out), "--reps", "300"]) == 0
    md = out.read_text()
    assert ("dqn-env 3 runs, dqn-llm 3 runs, ppo-env 3 runs, ppo-llm 3 runs, 50 evaluation "
            "episodes per run from seed 10000, trained on envpool, evaluated on highway-env; "
            "trained on highway-env, evaluated on highway-env;") in md
    assert "with 3 run(s) a cell's IQM trims nothing and is the mean of its runs" in md
    rows = {line.split(" | ")[0].lstrip("| "): line for line in md.splitlines()
            if line.startswith(("| Safety", "| RQ1", "| More"))}
    assert len(rows) == 7  # two return claims for DQN, then three claims each for DQN and PPO
    assert md.count("| ppo-llm | 3 |") == 1
    # PPO on the two rewards is one distribution here: no claim of it is reproduced
    ppo_rows = [v for v in rows.values() if "| ppo-llm - ppo-env |" in v]
    assert len(ppo_rows) == 3
    assert all("**not reproduced" in v for v in ppo_rows)
    safety = rows["Safety-aware: the LLM-shaped DQN crashes less often than the env DQN"]
    assert f"rate {crashes['dqn-llm'] - crashes['dqn-env']:.3f} [" in safety
    assert "P(X < Y) = 1.000 [1.000, 1.000]" in safety
    assert safety.endswith("**reproduced** |")
    # a run of another protocol: refused, one line naming it
    bad = json.loads((grid / "cells" / "dqn-llm__seed2" / "eval.json").read_text())
    bad["per_episode"], bad["episodes"] = bad["per_episode"][:20], 20
    (grid / "cells" / "dqn-llm__seed2" / "eval.json").write_text(json.dumps(bad))
    capsys.readouterr()
    assert claims.main(["--rq1", str(grid), "--out", str(out), "--reps", "300"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: cell dqn-llm mixes evaluation protocols") and "\n" not in err
    assert "dqn-llm__seed2: 20 episodes from seed 10000" in err


def styled(rng, name: str, seeds: int, lanes: float, headway: float, speed: float,
           ret: float = 20.0) -> dict[str, dict]:
    """A cell whose runs drive in a style: per-episode lane changes, headway and speed around
    the given means (each run its own mean), crashes at 0.2, returns around ``ret``."""
    runs = cell(rng, name, seeds, 0.2, ret)
    for ev in runs.values():
        mu = (rng.normal(lanes, 0.2), rng.normal(headway, 0.1), rng.normal(speed, 0.3))
        for e in ev["per_episode"]:
            e["lane_changes"] = int(rng.poisson(max(mu[0], 0.0)))
            e["mean_time_headway"] = float(rng.normal(mu[1], 0.3))
            e["mean_speed"] = float(rng.normal(mu[2], 1.0))
    return runs


def test_claims_md_decides_rq2_and_rq3_from_their_grids(tmp_path):
    """RQ2's return claims and RQ3's behaviour claims, each from its grid: a real difference is
    reproduced, one distribution is not, the reverse is called reversed, and a cell with too
    few runs is listed as not measured, naming its runs."""
    rng = np.random.default_rng(7)
    rq1 = _grid(tmp_path / "rq1", {"dqn-env": cell(rng, "dqn-env", 10, 0.5, 19.0),
                                   "dqn-llm": cell(rng, "dqn-llm", 10, 0.15, 21.0)})
    rq2 = _grid(tmp_path / "rq2", {
        "absolute": cell(rng, "absolute", 10, 0.2, 24.0),  # far above next-best: reproduced
        "next-best": cell(rng, "next-best", 10, 0.2, 18.0),
        "combined-c1": cell(rng, "combined-c1", 10, 0.2, 18.0),  # below absolute: reversed
        "combined-c3": cell(rng, "combined-c3", 10, 0.2, 18.0),  # c1's twin: not reproduced
        "combined-c0.5": cell(rng, "combined-c0.5", 1, 0.2, 18.0),  # one run: not measured
    })
    rq3 = _grid(tmp_path / "rq3", {
        "student-lookahead-conservative": styled(rng, "student-lookahead-conservative", 10,
                                                 lanes=0.5, headway=2.0, speed=20.0),
        "student-lookahead-aggressive": styled(rng, "student-lookahead-aggressive", 10,
                                               lanes=3.0, headway=1.0, speed=20.0)})
    out = tmp_path / "CLAIMS.md"
    assert claims.main(["--rq1", str(rq1), "--rq2", str(rq2), "--rq3", str(rq3), "--out",
                        str(out), "--reps", "300"]) == 0
    md = out.read_text()
    rows = {line.split(" | ")[1]: line for line in md.splitlines()
            if line.startswith(("| RQ2", "| RQ3"))}
    assert "**reproduced**" in rows["absolute - next-best"]
    assert "**reversed" in rows["combined-c1 - absolute"]
    assert "**not reproduced" in rows["combined-c1 - combined-c3"]
    assert "not measured yet (10 and 1 runs" in rows["combined-c1 - combined-c0.5"]
    assert "combined-c0.5 1 run," in md and "| combined-c0.5 | 1 |" in md
    rq3_rows = [line for line in md.splitlines() if line.startswith("| RQ3")]
    assert len(rq3_rows) == 4
    verdict = {r.split(" | ")[0]: r.rsplit("**", 2)[1] for r in rq3_rows}
    lanes, headway, speed, crashes = (verdict[k] for k in verdict)
    assert (lanes, headway) == ("reproduced", "reproduced")  # the styles differ here
    assert speed.startswith("not reproduced") and crashes.startswith("not reproduced")
    assert "| time headway [s] | speed [m/s] |" in md
    # a grid not given: the command that measures it
    assert claims.main(["--rq1", str(rq1), "--out", str(out), "--reps", "300"]) == 0
    assert "`offline-llmrl experiment rq3-10 --jobs 2 --no-video`" in out.read_text()


def test_two_pools_of_cells_from_two_grids_are_compared(tmp_path, capsys):
    """--pool: the runs of a cell in two grids pooled (the same cell and seed names kept apart),
    X - Y found where it is real and covered where there is none; a bad pool is one line."""
    rng = np.random.default_rng(11)
    a = _grid(tmp_path / "a", {"x": cell(rng, "x", 10, 0.05, 24.0), "y": cell(rng, "y", 10, 0.4, 18.0)})
    b = _grid(tmp_path / "b", {"x": cell(rng, "x", 10, 0.05, 24.0), "y": cell(rng, "y", 10, 0.4, 18.0)})
    name, runs = claims.load_pool(f"X={a}:x,{b}:x")
    assert name == "X" and len(runs) == 20 and "a/x__seed0" in runs and "b/x__seed0" in runs
    assert claims.main(["--pool", f"X={a}:x,{b}:x", "--pool", f"Y={a}:y,{b}:y",
                        "--reps", "300"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| X - Y |"))
    ret, crash, _lanes = row.split(" | ")[1:4]
    assert ret.endswith("(excludes 0)") and float(ret.split()[0]) > 3
    assert crash.endswith("(excludes 0)") and float(crash.split()[0]) < -0.2
    assert "| X | 20 |" in out and "| Y | 20 |" in out
    # the same distribution on both sides: the difference covers zero
    assert claims.main(["--pool", f"X={a}:x", "--pool", f"Z={b}:x", "--reps", "300"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines()
               if line.startswith("| X - Z |"))
    assert row.split(" | ")[2].endswith("(covers 0)")
    for bad, words in (([f"X={a}:x"], "--pool twice"),
                       ([f"X={a}:nope", f"Y={a}:y"], "no finished run of cell 'nope'"),
                       ([f"{a}:x", f"Y={a}:y"], "write NAME=GRID:CELL")):
        assert claims.main([arg for p in bad for arg in ("--pool", p)]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and "\n" not in err, err
