"""Read run folders and compare them: the one loader behind ``offline-llmrl compare``.

Every view reads each run's ``eval.json`` (50 held-out episodes, every episode kept) and the
``env_id`` of its ``config.yml``, under ``<grid>/cells/<cell>__seed<k>/``, and states its
intervals by one rule (``stats.INTERVALS``):

- ``pools``: two pools of runs, each the cells of one or more grids (``NAME=GRID:CELL,...``),
  and X - Y on the return IQM, the collision rate and lane changes.
- ``claims``: the paper's claims, point by point (``results/reported/CLAIMS.md``), with a
  Holm-adjusted verdict beside each.
- ``screens``: every cell of a grid against its env DQN and PPO, with the targets of the
  defaults (``configs/targets.yml``), each on its point estimate and with the probability over
  the bootstrap that it holds.
- ``targets``: the same targets for one pool against baseline pools.
- ``parity``: the equivalence tests a grid pre-registers (``equivalence:`` in its YAML): the
  difference's interval at the stated confidence inside the stated margins (two one-sided
  tests).

Cells or pools whose runs were trained or evaluated differently (sim, evaluation sim, env,
episodes, first seed) are refused, naming the runs. Runs that are byte-identical or share a
training seed are flagged, with the runs named, and get no verdict.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from offline_llmrl.experiments.grid import ExperimentError, parse_equivalence
from offline_llmrl.experiments.stats import (
    INTERVALS,
    MIN_RUNS,
    REPS,
    SEED,
    Comparison,
    check_protocol,
    compare_rates,
    compare_scores,
    degenerate,
    distinct_runs,
    format_interval,
    holm,
    iqm_and_mean,
    iqm_note,
    iqm_samples,
    per_episode,
    rate,
    rate_samples,
)
from offline_llmrl.paths import data_dir
from offline_llmrl.runs import RunFolder

Runs = Mapping[str, Mapping[str, Any]]  # run name -> its eval.json (with env_id)


class CompareError(ExperimentError):
    """Runs that cannot be compared as asked: one line naming the fix."""


# ----------------------------------------------------------------------------- loading


def _env_id(run: Path) -> str | None:
    """The env the run trained on, from its ``config.yml`` (None without one)."""
    folder = RunFolder(run)
    if not folder.config_file.is_file():
        return None
    return folder.saved_config().get("env_id")


def load_cells(grid: Path) -> dict[str, dict[str, dict]]:
    """cell -> {run folder name: its eval.json, with the run's ``env_id``}, in seed order."""
    if not (grid / "cells").is_dir():
        raise CompareError(f"{grid} is not an experiment folder (no cells/); name one made by "
                           "`offline-llmrl experiment` or released under results/reported")
    cells: dict[str, list[tuple[int, str, dict]]] = {}
    for ev_file in sorted((grid / "cells").glob("*/eval.json")):
        cell, _, seed = ev_file.parent.name.rpartition("__seed")
        if not seed.isdigit():
            continue
        ev = json.loads(ev_file.read_text())
        env_id = _env_id(ev_file.parent)
        if env_id is not None:
            ev.setdefault("env_id", env_id)
        cells.setdefault(cell, []).append((int(seed), ev_file.parent.name, ev))
    return {c: {name: ev for _, name, ev in sorted(v, key=lambda t: t[0])}
            for c, v in cells.items()}


def grid_spec(grid: Path) -> dict[str, Any]:
    f = grid / "grid.yml"
    return (yaml.safe_load(f.read_text()) or {}) if f.is_file() else {}


@dataclass(frozen=True)
class Pool:
    """Runs pooled under one name: the cells of one or more grids, of identical settings."""

    name: str
    runs: dict[str, dict]  # "<grid folder>/<run>" -> its eval.json


def load_pool(spec: str) -> Pool:
    """``NAME=GRID:CELL[,GRID:CELL...]``: the pool's name and its runs, each named
    ``<grid folder>/<run>`` so that cells of one name in two grids stay apart."""
    name, eq, members = spec.partition("=")
    if not eq or not name or not members:
        raise CompareError(f"pool {spec!r}: write NAME=GRID:CELL[,GRID:CELL...]")
    runs: dict[str, dict] = {}
    for member in members.split(","):
        grid, colon, cell = member.rpartition(":")
        if not colon or not grid or not cell:
            raise CompareError(f"pool {name}: {member!r} is not GRID:CELL")
        found = load_cells(Path(grid)).get(cell)
        if not found:
            raise CompareError(f"pool {name}: no finished run of cell {cell!r} in {grid} "
                               f"(cells/{cell}__seed<k>/eval.json)")
        runs.update({f"{Path(grid).name}/{run}": ev for run, ev in found.items()})
    return Pool(name, runs)


# ----------------------------------------------------------------------------- figures


def returns(runs: Runs) -> list[float]:
    return [float(ev["mean_env_reward"]) for ev in runs.values()]


# a per-episode figure a table may show beside the return: (column, eval.json key, digits)
COLUMNS = {"collision": ("collision rate", "crashed", 3),
           "success": ("success rate", "success", 3),
           "lanes": ("lane changes / ep", "lane_changes", 2),
           "headway": ("time headway [s]", "mean_time_headway", 2),
           "speed": ("speed [m/s]", "mean_speed", 2)}
# the metrics of targets and equivalence margins: their per-episode key (None: the return IQM)
METRIC_KEYS = {"return_iqm": None, "collision_rate": "crashed",
               "lane_changes_per_episode": "lane_changes", "success_rate": "success"}


def protocol(cells: Mapping[str, Runs]) -> tuple[int, int]:
    """The (episodes, first seed) every run of these cells was evaluated with; a cell, or the
    cells together, mixing protocols (or sims, or envs) is a ``StatsError`` naming the runs."""
    for cell, runs in cells.items():
        check_protocol(runs, what=f"cell {cell}")
    every = {f"{cell}: {name}": ev for cell, runs in cells.items() for name, ev in runs.items()}
    check_protocol(every, what="the cells compared")
    first = next(iter(every.values()))
    return int(first["episodes"]), int(first["eval_seed"])


def compare(x: Runs, y: Runs, key: str | None, side: str, reps: int | None = None,
            confidence: float | None = None) -> Comparison:
    """X against Y on the claim that X is ``side`` of Y: the IQM of the runs' mean returns
    (``key`` None), or the rate of a per-episode figure over runs x episodes (``key``)."""
    protocol({"x": x, "y": y})
    extra = {} if confidence is None else {"confidence": confidence}
    if key is None:
        out = compare_scores(returns(x), returns(y), side, reps, **extra)
    else:
        out = compare_rates(per_episode(x, key), per_episode(y, key), side, reps,
                            names=(list(x), list(y)), **extra)
    if out is None:
        raise CompareError("a cell without runs cannot be compared")
    return out


def flags(cells: Mapping[str, Runs]) -> list[str]:
    """One line per degenerate cell (``stats.degenerate``), naming its runs."""
    return [f"- **flagged** `{c}`: {'; '.join(d)}; no verdict rests on it"
            for c, runs in cells.items() if (d := degenerate(runs))]


def simulators(cells: Mapping[str, Runs]) -> str:
    """Which simulator trained the runs and which evaluated them, from their ``eval.json``
    (older files without the keys: highway-env both, the only one there was)."""
    seen = sorted({(ev.get("sim", "highway-env"), ev.get("eval_sim", "highway-env"))
                   for runs in cells.values() for ev in runs.values()})
    return "; ".join(f"trained on {t}, evaluated on {e}" for t, e in seen)


def cell_table(cells: Mapping[str, Runs], order: Sequence[str], columns: Sequence[str],
               reps: int | None = None) -> list[str]:
    """One row per cell of ``order`` that has runs: the IQM and mean of the runs' returns and
    each per-episode figure of ``columns`` over runs x episodes, with 95 % intervals."""
    heads = [COLUMNS[c][0] for c in columns]
    lines = ["| agent | runs | return IQM | return mean | " + " | ".join(heads) + " |",
             "| --- | --- | --- | --- | " + " | ".join("---" for _ in heads) + " |"]
    for c in order:
        if c not in cells:
            continue
        iqm, mean = iqm_and_mean(returns(cells[c]), reps) or (None, None)
        figures = [format_interval(rate(per_episode(cells[c], COLUMNS[k][1]), reps,
                                        names=list(cells[c]), distinct=distinct_runs(cells[c])),
                                   COLUMNS[k][2]) for k in columns]
        lines.append(f"| {c} | {len(cells[c])} | {format_interval(iqm, 2)} | "
                     f"{format_interval(mean, 2)} | " + " | ".join(figures) + " |")
    return lines + [""]


def verdict(cmp: Comparison, degenerate_cells: bool = False) -> str:
    if degenerate_cells:
        return "flagged (degenerate runs, see above)"
    return cmp.verdict


# ----------------------------------------------------------------------------- pools


def records(runs: Runs, key: str) -> bool:
    """Whether every episode of every run records ``key`` (``success``: a scenario with a
    goal; the straight highway and two-way have none)."""
    return bool(runs) and all(e.get(key) is not None
                              for ev in runs.values() for e in ev["per_episode"])


def pool_rows(x: Pool, y: Pool, reps: int | None = None) -> list[str]:
    """Each pool's figures, then X - Y on the return IQM, the collision rate, the success rate
    (where both pools' episodes record one) and lane changes, with the 95 % interval of the
    difference (each pool resampled on its own)."""
    cells = {x.name: x.runs, y.name: y.runs}
    protocol(cells)
    success = records(x.runs, "success") and records(y.runs, "success")
    figures = ("collision", "success", "lanes") if success else ("collision", "lanes")
    lines = cell_table(cells, (x.name, y.name), figures, reps)
    better = {"collision": "lower", "success": "higher", "lanes": "lower"}
    diffs = [(None, "higher", 2), *((COLUMNS[k][1], better[k], COLUMNS[k][2]) for k in figures)]
    heads = ["return IQM", *(COLUMNS[k][0] for k in figures)]
    lines += ["| difference | " + " | ".join(heads) + " |",
              "| --- | " + " | ".join("---" for _ in heads) + " |"]
    cols = []
    for key, side, digits in diffs:
        c = compare(x.runs, y.runs, key, side, reps)
        cols.append(f"{format_interval(c.difference, digits)} "
                    f"({'covers 0' if c.difference.contains(0) else 'excludes 0'})")
    lines.append(f"| {x.name} - {y.name} | " + " | ".join(cols) + " |")
    few = [f"{p.name} {len(p.runs)}" for p in (x, y) if len(p.runs) < MIN_RUNS]
    notes = flags(cells)
    if few:
        notes.append(f"- runs: {', '.join(few)}; a verdict needs {MIN_RUNS} runs a pool")
    return lines + ([""] + notes if notes else []) + ["", f"Intervals: {INTERVALS}"]


# ----------------------------------------------------------------------------- targets


@dataclass(frozen=True)
class Target:
    text: str
    metric: str
    op: str  # "at_most" | "at_least" | "below"
    bound: float | None = None  # a number, or the multiple of the baseline ``of``
    of: str | None = None  # "env" | "ppo": the baseline the bound is read from

    def needs(self) -> set[str]:
        return {self.of} if self.of else set()


def load_targets(path: Path | None = None) -> list[Target]:
    """The targets of ``configs/targets.yml`` (or ``path``); errors name the file and target."""
    path = path or data_dir("configs") / "targets.yml"
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise CompareError(f"{path}: cannot read the targets ({e.__class__.__name__})") from None
    out = []
    for i, t in enumerate(raw.get("targets") or []):
        where = f"{path}: targets[{i}]"
        if not isinstance(t, dict) or t.get("metric") not in METRIC_KEYS:
            raise CompareError(f"{where}: needs metric: one of {', '.join(METRIC_KEYS)}")
        ops = [k for k in ("at_most", "at_least", "below") if k in t]
        if len(ops) != 1:
            raise CompareError(f"{where}: give exactly one of at_most, at_least, below")
        op, v = ops[0], t[ops[0]]
        if op == "below":
            if v not in ("env", "ppo"):
                raise CompareError(f"{where}: below: env or ppo")
            out.append(Target(str(t.get("text", "")), t["metric"], op, None, v))
        elif isinstance(v, dict):
            if v.get("of") not in ("env", "ppo"):
                raise CompareError(f"{where}: {op}: {{of: env|ppo, times: k}}")
            out.append(Target(str(t.get("text", "")), t["metric"], op,
                              float(v.get("times", 1.0)), v["of"]))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append(Target(str(t.get("text", "")), t["metric"], op, float(v)))
        else:
            raise CompareError(f"{where}: {op}: a number or {{of: env|ppo, times: k}}")
    if not out:
        raise CompareError(f"{path}: no targets")
    return out


def _point(runs: Runs, metric: str, reps: int | None):
    key = METRIC_KEYS[metric]
    if key is None:
        iqm, _ = iqm_and_mean(returns(runs), reps)
        return iqm
    return rate(per_episode(runs, key), reps, names=list(runs), distinct=distinct_runs(runs))


def _samples(runs: Runs, metric: str, reps: int | None, stream: int) -> np.ndarray:
    rng = np.random.default_rng([SEED, stream])
    key = METRIC_KEYS[metric]
    if key is None:
        return iqm_samples(returns(runs), reps, rng)
    return rate_samples(per_episode(runs, key), reps, rng)


@dataclass(frozen=True)
class TargetResult:
    target: Target
    met: bool | None  # None: not judged (too few runs, or a baseline missing)
    figure: str  # what the point estimate says
    probability: float | None  # share of bootstrap resamples in which it holds


def judge_targets(x: Runs, baselines: Mapping[str, Runs], targets: Sequence[Target],
                  reps: int | None = None) -> list[TargetResult]:
    """Each target on X's point estimate against its baselines (``env``, ``ppo``), and the
    share of bootstrap resamples (X and each baseline resampled on their own) in which it
    holds."""
    out = []
    for i, t in enumerate(targets):
        base = baselines.get(t.of) if t.of else None
        if (t.of and not base) or len(x) < 2 or (base is not None and len(base) < 2):
            out.append(TargetResult(t, None, "not measured", None))
            continue
        px = _point(x, t.metric, reps)
        sx = _samples(x, t.metric, reps, 2 * i + 1)
        if t.op == "below":
            pb = _point(base, t.metric, reps)
            sb = _samples(base, t.metric, reps, 2 * i + 2)
            met = px.high < pb.low
            fig = f"upper end {px.high:.3f} against its lower end {pb.low:.3f}"
            prob = float(np.mean(sx < sb))
        else:
            if base is not None:
                pb = _point(base, t.metric, reps)
                sb = _samples(base, t.metric, reps, 2 * i + 2)
                bound, sbound = t.bound * pb.value, t.bound * sb
                fig = (f"{px.value / pb.value:.2f}x" if pb.value else "its figure is 0")
            else:
                bound, sbound = t.bound, t.bound
                fig = f"{px.value:.3f}"
            if t.op == "at_most":
                met, prob = px.value <= bound, float(np.mean(sx <= sbound))
            else:
                met, prob = px.value >= bound, float(np.mean(sx >= sbound))
        out.append(TargetResult(t, bool(met), fig, prob))
    return out


def format_target(r: TargetResult) -> str:
    if r.met is None:
        return "not measured"
    return f"{'met' if r.met else 'missed'}: {r.figure}; P = {r.probability:.2f}"


def target_rows(x: Pool, baselines: Mapping[str, Pool], targets: Sequence[Target] | None = None,
                reps: int | None = None) -> list[str]:
    """One pool's targets against its baselines: a line per target."""
    targets = targets or load_targets()
    cells = {x.name: x.runs, **{b.name: b.runs for b in baselines.values()}}
    protocol(cells)
    results = judge_targets(x.runs, {k: b.runs for k, b in baselines.items()}, targets, reps)
    lines = cell_table(cells, list(cells), ("collision", "lanes"), reps)
    lines += ["| target | verdict on the point estimates | P(holds) over the bootstrap |",
              "| --- | --- | --- |"]
    flagged = bool(degenerate(x.runs))
    for r in results:
        said = ("flagged" if flagged else "not measured" if r.met is None
                else "met" if r.met else "missed")
        p = "–" if r.probability is None else f"{r.probability:.2f}"
        lines.append(f"| {r.target.text} | {said} ({r.figure}) | {p} |")
    bad = flags(cells)
    return lines + ([""] + bad if bad else []) + [
        "", "P: the share of bootstrap resamples (each pool resampled on its own, as its "
        "intervals) in which the target holds.", "", f"Intervals: {INTERVALS}"]


# ----------------------------------------------------------------------------- screens


def _seeds(runs: Runs) -> set[str]:
    return {name.rsplit("__seed", 1)[1] for name in runs}


def screens(grid: Path, reps: int | None = None, baselines: Path | None = None,
            targets: Sequence[Target] | None = None) -> list[str]:
    """Every cell of ``grid`` against the env DQN (``reference``, ``dqn-env``) and the env PPO
    (``ppo-env``), with each target; ``baselines``: the grid whose ``dqn-env`` and ``ppo-env``,
    run on the same training seeds, are the baselines of a grid without its own."""
    targets = targets or load_targets()
    spec = grid_spec(grid)
    if not spec.get("cells"):
        raise CompareError(f"{grid}/grid.yml names no cells; name a grid folder made by "
                           "`offline-llmrl experiment`")
    ref_name = spec.get("reference", "dqn-env")
    cells = [(c["name"], c.get("label", c["name"])) for c in spec["cells"]]
    found = load_cells(grid)
    runs = {name: found.get(name, {}) for name, _ in cells}
    if baselines is not None:
        labels = {c["name"]: c.get("label", c["name"]) for c in grid_spec(baselines).get("cells", [])}
        base_found = load_cells(baselines)
        seeds = set().union(*(_seeds(r) for r in runs.values()))
        base = []
        for name in ("dqn-env", "ppo-env"):
            if name in runs:
                raise CompareError(f"{grid} has its own {name}; drop --baselines")
            got = base_found.get(name, {})
            if name == "dqn-env" and not got:
                raise CompareError(f"{baselines} has no finished dqn-env run; name a grid that does")
            if got and not seeds <= _seeds(got):
                raise CompareError(f"{baselines}'s {name} lacks training seeds "
                                   f"{', '.join(sorted(seeds - _seeds(got), key=int))} of {grid}; "
                                   "name a grid that ran them")
            if got:  # the same training seeds as the grid's cells, none beyond
                runs[name] = {k: v for k, v in got.items() if k.rsplit("__seed", 1)[1] in seeds}
                base.append((name, f"{labels.get(name, name)}, from {baselines.name}"))
        cells = base + cells
        ref_name = "dqn-env"
    live = {k: v for k, v in runs.items() if v}
    protocol(live)
    ref, ppo = runs.get(ref_name) or {}, runs.get("ppo-env") or {}
    heads = [t.text for t in targets]
    lines = ["| cell | runs | collision rate | minus env DQN | return IQM | minus env DQN | "
             "lane changes / episode | " + " | ".join(heads) + " |",
             "|---|---|---|---|---|---|---|" + "---|" * len(heads)]
    bad = {c for c, r in live.items() if degenerate(r)}
    for name, label in cells:
        r = runs.get(name) or {}
        if not r:
            lines.append(f"| {label} (`{name}`) | 0 | | | | | | "
                         + " | ".join("not measured" for _ in heads) + " |")
            continue
        iqm, _ = iqm_and_mean(returns(r), reps)
        col = rate(per_episode(r, "crashed"), reps, names=list(r), distinct=distinct_runs(r))
        lanes = rate(per_episode(r, "lane_changes"), reps, names=list(r), distinct=distinct_runs(r))
        d_col = d_ret = "—"
        if ref and name != ref_name and len(r) >= 2 and len(ref) >= 2:
            d_col = format_interval(compare(r, ref, "crashed", "lower", reps).difference)
            d_ret = format_interval(compare(r, ref, None, "higher", reps).difference, 2)
        if name in (ref_name, "ppo-env") or not ref:
            verdicts = ["baseline"] * len(heads)
        elif name in bad:
            verdicts = ["flagged"] * len(heads)
        else:
            verdicts = [format_target(t) for t in
                        judge_targets(r, {"env": ref, "ppo": ppo}, targets, reps)]
        lines.append(f"| {label} (`{name}`) | {len(r)} | {format_interval(col)} | {d_col} | "
                     f"{format_interval(iqm, 2)} | {d_ret} | {format_interval(lanes, 2)} | "
                     + " | ".join(verdicts) + " |")
    return lines + ([""] + flags(live) if bad else [])


def screens_text(grid: Path, reps: int | None = None, baselines: Path | None = None) -> str:
    spec = grid_spec(grid)
    return "\n".join([
        f"# {spec.get('title') or grid.name}: every cell against the env DQN and PPO", "",
        "Every run evaluated under the held-out protocol (the same episodes for every run). "
        "Each target of the defaults (`configs/targets.yml`) is given on the point estimates "
        "and with P, the share of bootstrap resamples in which it holds.", "",
        *screens(grid, reps, baselines), "", f"Intervals: {INTERVALS}", ""])


# ----------------------------------------------------------------------------- parity


def parity(grid: Path, reps: int | None = None) -> tuple[list[str], dict[str, bool | None]]:
    """The equivalence tests ``grid`` pre-registers (``equivalence:`` in its grid.yml): for each
    pair X, Y and each margin m, the interval of X - Y at the stated confidence inside -m..+m.
    Returns the lines and, per pair, True (equivalent on every margin), False (not shown), or
    None (not judged: too few runs, or flagged runs)."""
    spec = grid_spec(grid)
    names = [c["name"] for c in spec.get("cells", [])]
    eq = parse_equivalence(spec.get("equivalence"), names, f"{grid}/grid.yml")
    if eq is None:
        raise CompareError(f"{grid}/grid.yml pre-registers no equivalence: block (margins, pairs); "
                           "add one before the runs, as experiments/sim.yml does")
    cells = load_cells(grid)
    conf, margins = eq["confidence"], eq["margins"]
    labels = {c["name"]: c.get("label", c["name"]) for c in spec.get("cells", [])}
    lines = ["Margins stated before the runs: "
             + ", ".join(f"{k.replace('_', ' ')} within ±{m:g}" for k, m in margins.items())
             + f"; equivalent where the {conf:.0%} interval of the difference (two one-sided "
             f"tests at {(1 - conf) / 2:.0%}) lies inside every margin; at least "
             f"{eq['min_runs']} runs a cell.", ""]
    out: dict[str, bool | None] = {}
    for x, y in eq["pairs"]:
        rx, ry = cells.get(x, {}), cells.get(y, {})
        pair = f"{x} - {y}"
        lines += [f"### {labels.get(x, x)} against {labels.get(y, y)}", ""]
        if not rx or not ry:
            lines += [f"not measured ({len(rx)} and {len(ry)} runs)", ""]
            out[pair] = None
            continue
        ux, uy = _unsim(rx), _unsim(ry)
        protocol({x: ux, y: uy})  # two training sims by design, one protocol
        lines += cell_table({x: rx, y: ry}, (x, y), ("collision", "lanes"), reps)
        lines += [f"| {pair} | {conf:.0%} interval | margin | equivalent | 95 % interval | "
                  "difference |", "| --- | --- | --- | --- | --- | --- |"]
        verdicts = []
        for metric, m in margins.items():
            key = METRIC_KEYS[metric]
            cmp90 = compare(ux, uy, key, "higher", reps, confidence=conf)
            cmp95 = compare(ux, uy, key, "higher", reps)
            inside = -m < cmp90.difference.low and cmp90.difference.high < m
            verdicts.append(inside)
            d95 = cmp95.difference
            diff = ("none found" if d95.contains(0) else
                    ("X higher" if d95.low > 0 else "X lower"))
            digits = 2 if key is None else 3
            lines.append(f"| {metric.replace('_', ' ')} | "
                         f"{format_interval(cmp90.difference, digits)} | ±{m:g} | "
                         f"{'yes' if inside else 'no'} | {format_interval(d95, digits)} | "
                         f"{diff} |")
        few = min(len(rx), len(ry)) < eq["min_runs"]
        bad = flags({x: rx, y: ry})
        if bad:
            out[pair] = None
            lines += ["", *bad, "- verdict: not judged (flagged runs)"]
        elif few:
            out[pair] = None
            lines += ["", f"- verdict: not judged yet ({len(rx)} and {len(ry)} runs; the "
                      f"margins were stated for {eq['min_runs']} a cell)"]
        else:
            out[pair] = all(verdicts)
            lines += ["", "- verdict: **equivalent within the margins**" if all(verdicts) else
                      "- verdict: **not shown equivalent** (an interval reaches past its margin)"]
        lines.append("")
    return lines + [f"Intervals: {INTERVALS} The equivalence columns use the same construction "
                    f"at {conf:.0%}."], out


def _unsim(runs: Runs) -> dict[str, dict]:
    """The runs with their training sim left out of the protocol: a parity pair compares
    agents trained on two sims, evaluated alike."""
    return {k: {**v, "sim": "-"} for k, v in runs.items()}


def parity_text(grid: Path, reps: int | None = None) -> tuple[str, dict[str, bool | None]]:
    spec = grid_spec(grid)
    lines, out = parity(grid, reps)
    return "\n".join([f"# {spec.get('title') or grid.name}: equivalence", "", *lines, ""]), out


# ----------------------------------------------------------------------------- claims

Claim = tuple[str, str, Comparison, bool]  # (the claim, "X - Y", the comparison, flagged)


def grid_header(grid: Path, cells: Mapping[str, Runs]) -> list[str]:
    """The grid, its runs per cell, the protocol and the simulators, and a warning where a
    cell has fewer runs than a verdict needs."""
    episodes, seed = protocol(cells)
    spec = grid_spec(grid)
    n = {c: len(v) for c, v in cells.items()}
    lines = [f"Grid `{grid.as_posix()}` ({spec.get('title', '')}): "
             + ", ".join(f"{c} {k} run{'' if k == 1 else 's'}" for c, k in n.items())
             + f", {episodes} evaluation episodes per run from seed {seed}, "
             + simulators(cells) + "; " + iqm_note(list(n.values())) + ".", ""]
    if n and min(n.values()) < MIN_RUNS:
        lines += [f"With {min(n.values())} run{'' if min(n.values()) == 1 else 's'} a cell, no "
                  f"verdict: one needs {MIN_RUNS} runs a cell.", ""]
    bad = flags(cells)
    return lines + (bad + [""] if bad else [])


def claim_rows(claims: Sequence[Claim], adjusted: Sequence[float]) -> list[str]:
    lines = ["| claim | X - Y | difference (95 % interval) | P(improvement) | verdict | "
             "p | after Holm |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for (text, pair, cmp, bad), p_adj in zip(claims, adjusted, strict=True):
        sign = ">" if cmp.side == "higher" else "<"
        digits = 3 if cmp.what == "rate" else 2
        v = verdict(cmp, bad)
        holds = "–" if v != "reproduced" else ("holds" if p_adj < 0.05 else "does not hold")
        lines.append(f"| {text} | {pair} | {cmp.what} {format_interval(cmp.difference, digits)} | "
                     f"P(X {sign} Y) = {format_interval(cmp.improvement)} | **{v}** | "
                     f"{cmp.p:.4f} | {p_adj:.4f} ({holds}) |")
    return lines


RQ1_CELLS = ("dqn-env", "ppo-env", "dqn-llm", "ppo-llm")
RQ2_CELLS = ("absolute", "next-best", "combined-c0.5", "combined-c1", "combined-c3")
# the paper's RQ2 claims on the return: (claim, X, Y)
RQ2_CLAIMS = (
    ("RQ2: the precise answer (absolute: 1 for the model's answer) gives a higher return than "
     "two answers (next-best: 0.5 for the second)", "absolute", "next-best"),
    ("RQ2: the combined reward (c = 1, the paper's) gives a higher return than the absolute "
     "LLM reward alone", "combined-c1", "absolute"),
    ("RQ2: equal weights (c = 1 = a = b) give a higher return than a lighter LLM weight "
     "(c = 0.5)", "combined-c1", "combined-c0.5"),
    ("RQ2: equal weights (c = 1 = a = b) give a higher return than a heavier LLM weight "
     "(c = 3, this package's default)", "combined-c1", "combined-c3"),
)
RQ3_CELLS = ("student-lookahead-default", "student-lookahead-conservative",
             "student-lookahead-aggressive")
CONSERVATIVE, AGGRESSIVE = "student-lookahead-conservative", "student-lookahead-aggressive"
# RQ3: (claim, per-episode key, side of the conservative style's agent against the aggressive)
RQ3_CLAIMS = (
    ("RQ3: the conservative prompt's agent changes lanes less than the aggressive prompt's",
     "lane_changes", "lower"),
    ("RQ3: the conservative prompt's agent keeps a longer time headway than the aggressive "
     "prompt's", "mean_time_headway", "higher"),
    ("RQ3: the conservative prompt's agent drives slower than the aggressive prompt's",
     "mean_speed", "lower"),
    ("RQ3: the conservative prompt's agent crashes less often than the aggressive prompt's",
     "crashed", "lower"),
)


def _bad(cells: Mapping[str, Runs], *names: str) -> bool:
    return any(degenerate(cells.get(c, {})) for c in names)


def rq1_claims(cells: Mapping[str, Runs], reps: int | None) -> list[Claim]:
    llm, dqn = cells.get("dqn-llm", {}), cells.get("dqn-env", {})
    claims: list[Claim] = []
    for ref in ("dqn-env", "ppo-env"):
        if llm and ref in cells:
            claims.append((f"RQ1: the combined LLM reward gives a higher evaluation return than "
                           f"{ref.upper().replace('-ENV', '')} on the env reward",
                           f"dqn-llm - {ref}", compare(llm, cells[ref], None, "higher", reps),
                           _bad(cells, "dqn-llm", ref)))
    if llm and dqn:
        bad = _bad(cells, "dqn-llm", "dqn-env")
        claims.append(("More human-like: the LLM-shaped DQN changes lanes less than the env DQN",
                       "dqn-llm - dqn-env", compare(llm, dqn, "lane_changes", "lower", reps), bad))
        claims.append(("Safety-aware: the LLM-shaped DQN crashes less often than the env DQN",
                       "dqn-llm - dqn-env", compare(llm, dqn, "crashed", "lower", reps), bad))
    ppo_llm, ppo = cells.get("ppo-llm", {}), cells.get("ppo-env", {})
    if ppo_llm and ppo:  # the paper's agents are DQN and PPO: the same claims for PPO
        bad = _bad(cells, "ppo-llm", "ppo-env")
        claims.append(("RQ1: the combined LLM reward gives PPO a higher evaluation return than "
                       "PPO on the env reward", "ppo-llm - ppo-env",
                       compare(ppo_llm, ppo, None, "higher", reps), bad))
        claims.append(("More human-like: the LLM-shaped PPO changes lanes less than the env PPO",
                       "ppo-llm - ppo-env", compare(ppo_llm, ppo, "lane_changes", "lower", reps),
                       bad))
        claims.append(("Safety-aware: the LLM-shaped PPO crashes less often than the env PPO",
                       "ppo-llm - ppo-env", compare(ppo_llm, ppo, "crashed", "lower", reps), bad))
    return claims


def measured(cells: Mapping[str, Runs], *names: str) -> bool:
    """Whether each of ``names`` has the runs a verdict needs."""
    return all(len(cells.get(c, {})) >= MIN_RUNS for c in names)


def not_measured(text: str, x: str, y: str, cells: Mapping[str, Runs]) -> str:
    return (f"| {text} | {x} - {y} | not judged yet ({len(cells.get(x, {}))} and "
            f"{len(cells.get(y, {}))} runs; a verdict needs {MIN_RUNS} each) | | | | |")


def rq2_claims(cells: Mapping[str, Runs], reps: int | None) -> list[Claim]:
    return [(text, f"{x} - {y}", compare(cells[x], cells[y], None, "higher", reps),
             _bad(cells, x, y)) for text, x, y in RQ2_CLAIMS if measured(cells, x, y)]


def rq3_claims(cells: Mapping[str, Runs], reps: int | None) -> list[Claim]:
    if not measured(cells, CONSERVATIVE, AGGRESSIVE):
        return []
    pair = f"{CONSERVATIVE.removeprefix('student-lookahead-')} - " \
           f"{AGGRESSIVE.removeprefix('student-lookahead-')}"
    bad = _bad(cells, CONSERVATIVE, AGGRESSIVE)
    return [(text, pair, compare(cells[CONSERVATIVE], cells[AGGRESSIVE], key, side, reps), bad)
            for text, key, side in RQ3_CLAIMS]


def relative(grid: Path, root: Path | None) -> Path:
    """``grid`` as written in CLAIMS.md: relative to ``root`` where it lies in it."""
    if root is not None and grid.is_absolute() and grid.resolve().is_relative_to(root):
        return grid.resolve().relative_to(root)
    return grid


HEADLINE_CELLS = ("dqn-env", "ppo-env", "dqn-llm", "dqn-lookahead")


def claims_text(rq1: Path, rq2: Path | None = None, rq3: Path | None = None,
                reps: int = REPS, command: str = "", root: Path | None = None,
                headline: Path | None = None) -> str:
    """CLAIMS.md: the paper's claims, point by point, with a Holm-adjusted verdict beside each
    (over every claim of the file); ``headline``: the RQ1 claims again on the pre-registered
    headline grid, first."""
    sections = [("The headline: RQ1 on pre-registered seeds", "headline", headline,
                 HEADLINE_CELLS, ("collision", "lanes"), rq1_claims, None)] if headline else []
    rq1_title = ("RQ1 and behaviour, PPO included (not pre-registered: the grid's seeds took part "
                 "in choosing the defaults)" if headline else "RQ1 and behaviour")
    sections += [(rq1_title, "rq1", rq1, RQ1_CELLS, ("collision", "lanes"), rq1_claims,
                 None),
                ("RQ2: which shaping wins", "rq2", rq2, RQ2_CELLS, ("collision", "lanes"),
                 rq2_claims, ("absolute against next-best, and the LLM weight c of the combined "
                              "reward (equal weights best)")),
                ("RQ3: does the prompt change behaviour", "rq3", rq3, RQ3_CELLS,
                 ("collision", "lanes", "headway", "speed"), rq3_claims,
                 "prompt variants change lane changes, headway and speed")]
    built = []
    for title, name, grid, order, columns, make, what in sections:
        if grid is None:
            built.append((title, name, None, [], [], what))
            continue
        grid = relative(grid, root)
        cells = load_cells(grid)
        head = grid_header(grid, cells) + cell_table(cells, order, columns, reps)
        claims = make(cells, reps)
        missing = []
        if name == "rq2":
            missing = [not_measured(t, x, y, cells) for t, x, y in RQ2_CLAIMS
                       if not measured(cells, x, y)]
        if name == "rq3" and not claims:
            missing = [not_measured(t, CONSERVATIVE, AGGRESSIVE, cells) for t, _, _ in RQ3_CLAIMS]
        built.append((title, name, head, claims, missing, what))
    every = [c for _, _, _, claims, _, _ in built for c in claims]
    adjusted = holm([c[2].p for c in every])
    text = ["# The paper's claims, point by point", "",
            f"Made by `{command}` from the committed runs' `eval.json` files. Each verdict comes "
            "from the 95 % interval of the difference X - Y between two cells: *reproduced* "
            "only where it excludes zero on the paper's side, *reversed* where it excludes zero "
            "on the other side, *not reproduced* where it covers zero; a cell needs "
            f"{MIN_RUNS} runs for a verdict, and a cell with byte-identical runs or a repeated "
            "training seed is flagged instead. P(improvement), the probability that a run of X "
            "is on the paper's side of a run of Y, is printed beside it.", "",
            f"Intervals: {INTERVALS}", "",
            f"Many claims at once: {len(every)} verdicts are read here, so some could be "
            "reproduced by chance alone. *p* is each difference's two-sided bootstrap p-value "
            "(twice the share of resampled differences on the far side of 0); *after Holm* is "
            f"it adjusted by Holm's step-down procedure over all {len(every)} claims, and a "
            "reproduced verdict *holds* after Holm where that is under 0.05, which keeps the "
            "chance of any false *reproduced* among them at or under 5 %.", ""]
    i = 0
    for k, (title, name, head, claims, missing, what) in enumerate(built):
        text += ([""] if k else []) + [f"## {title}", ""]
        if head is None:
            text.append(f"- **{name.upper()}** ({what}): not measured under the 50-episode "
                        f"protocol yet. Command (10 seeds, the bundled model with the "
                        f"defaults, trained on EnvPool): `offline-llmrl experiment "
                        f"{name}-10 --jobs 2 --no-video`.")
            continue
        text += head + claim_rows(claims, adjusted[i:i + len(claims)]) + missing
        i += len(claims)
    return "\n".join(text) + "\n"


__all__ = ["CompareError", "Pool", "Target", "TargetResult", "claims_text", "compare",
           "judge_targets", "load_cells", "load_pool", "load_targets", "parity", "parity_text",
           "pool_rows", "screens", "screens_text", "target_rows"]
