"""An experiment folder's report from its finished runs: CSV, Markdown tables, figures, HTML.

Every table cell is a point estimate over the cell's runs with its 95 % stratified bootstrap
interval (``stats``, from rliable), printed ``value [low, high]``: the mean over runs of each
run's figure; for the evaluation return also the IQM and the probability of improvement over
the grid's reference cell; the collision rate over all evaluation episodes of all runs.
"""

from __future__ import annotations

import csv
import html
import math
import os
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any
from urllib.parse import quote

from offline_llmrl.config import TrainConfig
from offline_llmrl.evaluation import eval_seeds
from offline_llmrl.experiments import stats
from offline_llmrl.experiments.grid import (
    BEHAVIOUR_METRICS,
    METRIC_ALIASES,
    METRICS,
    VIDEO_STEM,
    Cell,
    ExperimentError,
    Grid,
    find_video,
    load_experiment,
    run_dir,
    train_config,
)
from offline_llmrl.rewards.step import WEIGHTED, CombinedWeights
from offline_llmrl.runs import RunFolder
from offline_llmrl.video import record_episode

CSV_COLUMNS = ("grid", "cell", "label", "env_id", "sim", "eval_sim", "seed", "algo", "reward",
               "backend", "prompt",
               "weight_a", "weight_b", "weight_c", "timesteps", "train_timesteps",
               "train_episodes", "eval_episodes", "eval_seed", "eval_seeds", *METRICS,
               "std_env_reward", *(f"paid_{k}" for k in ("model", "cache", "student",
                                                          "stand_in", "none")),
               "stand_in", "audit_agreement", "run")
PAID = ("model", "cache", "student", "stand_in", "none")  # who paid a step's LLM term
# stats.csv: one row per cell; each estimate as <name>, <name>_low, <name>_high
STATS_ESTIMATES = ("return_iqm", "return_mean", "collision_rate", "prob_improvement")
STATS_COLUMNS = ("grid", "cell", "label", "env_id", "sim", "eval_sim", "runs", "eval_episodes",
                 "eval_seeds",
                 "reference", *(f"{k}{s}" for k in STATS_ESTIMATES for s in ("", "_low", "_high")),
                 "collision_episodes")

# the table's figures kept per episode in eval.json: each shown as a rate over runs x episodes
EPISODE_KEYS = {"collision_rate": "crashed", "lane_changes_per_episode": "lane_changes",
                "mean_speed": "mean_speed", "mean_time_headway": "mean_time_headway",
                "share_headway_under_1s": "share_headway_under_1s",
                "rules_agreement": "rules_agreement"}


def require_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ExperimentError("the report's figures need matplotlib: pip install matplotlib") from None


# evaluation metrics renamed since: old eval.json files still fill the new columns
_OLD_NAMES = {new: old for old, new in METRIC_ALIASES.items()}


def collect_rows(grid: Grid, out: Path) -> list[dict[str, Any]]:
    """One row per finished cell and seed, in grid order."""
    rows = []
    for c in grid.cells:
        for seed in c.seeds(grid.seeds):
            folder = RunFolder(run_dir(out, c.name, seed))
            if not folder.is_evaluated():  # a release keeps model.zip for a few seeds only
                continue
            cfg = (folder.load_config() if folder.config_file.is_file()
                   else TrainConfig.from_dict(c.config, where=f"cell {c.name}"))
            summary, ev = folder.summary() or {}, folder.evaluation() or {}
            keys = WEIGHTED.get(cfg.reward.name, ())
            # what the run trained with: its summary records the shipped defaults
            # (configs/rewards.yml) under its own; a run without that record predates the shipped
            # defaults and trained at its own weights over the class's (the paper's a = b = c = 1)
            weights = ((summary.get("reward_weights")
                        or {**asdict(CombinedWeights()), **cfg.reward.weights}) if keys else {})
            episodes, first = ev.get("episodes"), ev.get("eval_seed")
            row: dict[str, Any] = {
                "grid": grid.name, "cell": c.name, "label": c.label, "env_id": cfg.env_id,
                "sim": cfg.sim, "eval_sim": cfg.eval_sim, "seed": seed,
                "algo": cfg.algo, "reward": cfg.reward.name, "backend": cfg.llm.backend,
                "prompt": cfg.llm.prompt,
                **{f"weight_{k}": (float(weights[k]) if k in keys else None) for k in "abc"},
                "timesteps": cfg.timesteps, "train_timesteps": summary.get("timesteps"),
                "train_episodes": summary.get("episodes"), "eval_episodes": ev.get("episodes"),
                "eval_seed": first,
                "eval_seeds": ev.get("eval_seeds") or (eval_seeds(first, episodes)
                                                       if first is not None and episodes else None),
                "train_wall_s": summary.get("wall_s"),
                "run": os.path.relpath(folder.path, out),
            }
            row.update(paid_shares(summary, cfg))
            for m in (*METRICS, "std_env_reward"):
                if m not in row:
                    row[m] = (summary.get(m) if m.startswith("last20_")
                              else ev.get(m, ev.get(_OLD_NAMES.get(m, m))))
            rows.append(row)
    return rows


def paid_shares(summary: dict[str, Any], cfg: TrainConfig) -> dict[str, Any]:
    """A run's ``paid_<source>`` shares of steps, its stand-in and warm audit agreement: from
    ``summary.json``'s ``paid_by``, or for runs written before it from the reward student's
    counts (``from_cold`` was the stand-in); a backend that answered every step itself paid them
    all (cache hits among them). Empty for a run with no LLM term."""
    paid = summary.get("paid_by")
    if paid:
        return {**{f"paid_{k}": paid.get(k) for k in PAID}, "stand_in": paid.get("stand_in_name"),
                "audit_agreement": paid.get("audit_agreement")}
    st = summary.get("reward_student")
    if st:
        counts = {"model": st.get("from_llm", 0), "cache": st.get("from_cache", 0),
                  "student": st.get("from_student", 0),
                  "stand_in": st.get("from_cold", 0) if st.get("cold", "rules") == "rules" else 0,
                  "none": st.get("from_cold", 0) if st.get("cold") == "none" else 0}
        n = sum(counts.values())
        return {**{f"paid_{k}": round(v / n, 4) if n else None for k, v in counts.items()},
                "stand_in": "twin" if st.get("cold", "rules") == "rules" else "none",
                "audit_agreement": st.get("warm_audit_agreement")}
    if cfg.llm.backend != "none" and cfg.reward.spec.needs_llm and cfg.reward.spec.per == "step":
        return {"paid_model": 1.0, **{f"paid_{k}": 0.0 for k in PAID[1:]}, "stand_in": "none"}
    return {}


def paid_note(rows: list[dict[str, Any]]) -> str:
    """The mean share of steps each source paid over a cell's runs: model / cache / student /
    stand-in (``–`` for a cell with no LLM term)."""
    shares = []
    for k in ("model", "cache", "student", "stand_in"):
        vals = [_num(r.get(f"paid_{k}")) for r in rows]
        vals = [v for v in vals if v is not None]
        if not vals:
            return "–"
        shares.append(f"{100 * sum(vals) / len(vals):.0f}")
    return " / ".join(shares) + " %"


def _num(v: Any) -> float | None:
    if v is None or v == "":
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


RETURN_IQM = "eval return IQM"


def poi_header(grid: Grid) -> str:
    if grid.one_reference:
        return f"P(eval return > {grid.reference_cell.name})"
    return "P(eval return > its reference)"


def references_note(grid: Grid) -> str:
    """Which cell each cell is compared with, where they are not all the same."""
    if grid.one_reference:
        return f"the reference cell {grid.reference_cell.name}"
    pairs = [f"{c.name} with {grid.reference_of(c.name).name}" for c in grid.cells
             if grid.reference_of(c.name).name != c.name]
    return f"its reference cell ({'; '.join(pairs)}; the others with themselves)"


class Estimates:
    """The interval estimates of a grid's cells from their finished runs, each computed once."""

    def __init__(self, grid: Grid, out: Path, rows: list[dict[str, Any]]) -> None:
        self.grid, self.out = grid, Path(out)
        self.rows = {c.name: [r for r in rows if r["cell"] == c.name] for c in grid.cells}
        self._memo: dict[tuple[str, str], Any] = {}

    def _once(self, key: tuple[str, str], make: Callable[[], Any]) -> Any:
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    def values(self, cell: str, metric: str) -> list[float]:
        """The finite per-run values of ``metric`` (one per seed)."""
        return [x for x in (_num(r.get(metric)) for r in self.rows.get(cell, [])) if x is not None]

    def episodes(self, cell: str, key: str) -> list[list[float]] | None:
        """Runs x evaluation episodes of a per-episode figure (``crashed`` as 0/1); None if a
        run's eval.json has no per-episode records of it (written before they were kept)."""
        matrix = []
        for ev in self.evaluations(cell).values():
            eps = ev.get("per_episode")
            if not eps or any(e.get(key) is None for e in eps):
                return None
            matrix.append([float(e[key]) for e in eps])
        return matrix or None

    def evaluations(self, cell: str) -> dict[str, dict]:
        """run name -> its eval.json, for the cell's finished runs (each file read once)."""
        return self._once((cell, "evaluations"), lambda: {
            r["run"]: RunFolder(self.out / r["run"]).evaluation() or {}
            for r in self.rows.get(cell, [])})

    def flags(self, cell: str) -> list[str]:
        """What makes the cell's runs less than they look (``stats.degenerate``)."""
        return self._once((cell, "flags"), lambda: stats.degenerate(self.evaluations(cell)))

    def crashes(self, cell: str) -> list[list[float]] | None:
        """Runs x evaluation episodes, 1 for a crash (``episodes`` of ``crashed``)."""
        return self.episodes(cell, "crashed")

    def metric(self, cell: str, metric: str) -> stats.Interval | None:
        """A per-episode figure as a rate over all episodes of all runs (runs, then episodes
        within each drawn run: ``stats.INTERVALS``); any other figure the mean over runs."""
        key = EPISODE_KEYS.get(metric)
        if key is not None:
            matrix = self.episodes(cell, key)
            if matrix is not None:
                names = [r["run"] for r in self.rows.get(cell, [])]
                return self._once((cell, metric), lambda: stats.rate(
                    matrix, names=names, distinct=stats.distinct_runs(self.evaluations(cell))))
        return self._once((cell, metric), lambda: stats.mean(self.values(cell, metric)))

    def iqm(self, cell: str) -> stats.Interval | None:
        def make() -> stats.Interval | None:
            both = stats.iqm_and_mean(self.values(cell, "mean_env_reward"))
            return both[0] if both else None
        return self._once((cell, "iqm"), make)

    def improvement(self, cell: str) -> stats.Interval | None:
        """P(a run of ``cell`` returns more than a run of the reference cell)."""
        ref = self.grid.reference_of(cell).name
        return self._once((cell, "poi"), lambda: stats.probability_of_improvement(
            self.values(cell, "mean_env_reward"), self.values(ref, "mean_env_reward")))

    def columns(self, metrics: list[str]) -> list[tuple[str, Callable[[str], Any]]]:
        """(header, cell -> interval) per table column; the evaluation return brings its IQM
        and the probability of improvement over the reference cell with it."""
        cols: list[tuple[str, Callable[[str], Any]]] = []
        for m in metrics:
            if m == "mean_env_reward":
                cols.append((RETURN_IQM, self.iqm))
            cols.append((METRICS[m][0], lambda c, m=m: self.metric(c, m)))
            if m == "mean_env_reward":
                cols.append((poi_header(self.grid), self.improvement))
        return cols

    def stats_row(self, cell: Cell) -> dict[str, Any]:
        mine = self.rows.get(cell.name, [])
        row: dict[str, Any] = {
            "grid": self.grid.name, "cell": cell.name, "label": cell.label,
            "env_id": mine[0]["env_id"] if mine else None,
            "sim": "/".join(sorted({str(r["sim"]) for r in mine})) or None,
            "eval_sim": "/".join(sorted({str(r["eval_sim"]) for r in mine})) or None,
            "runs": len(mine),
            "eval_episodes": "/".join(sorted({str(r["eval_episodes"]) for r in mine})) or None,
            "eval_seeds": "/".join(sorted({str(r["eval_seeds"]) for r in mine})) or None,
            "reference": self.grid.reference_of(cell.name).name}
        crashes = self.crashes(cell.name)
        row["collision_episodes"] = sum(map(len, crashes)) if crashes else None
        for key, iv in (("return_iqm", self.iqm(cell.name)),
                        ("return_mean", self.metric(cell.name, "mean_env_reward")),
                        ("collision_rate", self.metric(cell.name, "collision_rate")),
                        ("prob_improvement", self.improvement(cell.name))):
            row[key], row[f"{key}_low"], row[f"{key}_high"] = (
                (iv.value, iv.low, iv.high) if iv is not None else (None, None, None))
        return row


def write_stats_csv(est: Estimates, path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=STATS_COLUMNS)
        w.writeheader()
        for c in est.grid.cells:
            r = est.stats_row(c)
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in STATS_COLUMNS})


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in CSV_COLUMNS})


def _tables(grid: Grid, est: Estimates) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, body) per research-question table."""
    out = []
    for t in grid.tables:
        cols = est.columns(t.metrics)
        header = ["agent", "cell", "runs", "trained on / evaluated on", *(h for h, _ in cols),
                  "paid by model / cache / student / stand-in"]
        body = []
        for c in grid.table_cells(t):
            mine = est.rows.get(c.name, [])
            runs = len(mine)
            sims = "/".join(sorted({f"{r['sim']} / {r['eval_sim']}" for r in mine})) or "–"
            body.append([c.label, c.name, f"{runs}/{len(c.seeds(grid.seeds))}", sims,
                         *(stats.format_interval(get(c.name)) for _, get in cols),
                         paid_note(mine)])
        out.append((t.title, header, body))
    return out


def _setup_line(grid: Grid, rows: list[dict[str, Any]]) -> str:
    cfgs = [train_config(c, grid.seeds[0]) for c in grid.cells]
    steps = sorted({c.timesteps for c in cfgs})
    backends = sorted({f"{c.llm.backend} ({c.llm.prompt})" if c.llm.backend != "none" else "none"
                       for c in cfgs})
    total = sum(len(c.seeds(grid.seeds)) for c in grid.cells)
    fewer = [c for c in grid.cells if len(c.seeds(grid.seeds)) < len(grid.seeds)]
    counts = "/".join(sorted({str(len(c.seeds(grid.seeds))) for c in fewer}))
    screens = f"; {len(fewer)} screening cells on their first {counts} seed(s)" if fewer else ""
    runs = [n for n in (sum(r["cell"] == c.name for r in rows) for c in grid.cells) if n]
    iqm = (f"{RETURN_IQM}: " + stats.iqm_note(runs)) if runs else f"{RETURN_IQM}: no finished run"
    return (f"{len(rows)} of {total} runs finished ({len(grid.cells)} cells x seeds "
            f"{', '.join(map(str, grid.seeds))}{screens}); {'/'.join(map(str, steps))} training steps; "
            f"backends {', '.join(backends)}; evaluation: {grid.episodes} episodes per run on the "
            f"unshaped env, seeds {eval_seeds(grid.eval_seed, grid.episodes)} (held out: no "
            f"training run resets with them). Cells show value [low, high]. Intervals: "
            f"{stats.INTERVALS} {RETURN_IQM}: the interquartile mean of the runs' mean returns; "
            f"the figures kept per episode (collision rate, lane changes, speed, headway, rules "
            f"agreement): over all episodes of all runs; train time: the mean over runs; "
            f"{poi_header(grid)}: the probability that a run of the cell returns more than a "
            f"run of {references_note(grid)} (0.5: no difference). "
            f"One run: the value alone. {iqm}.")


def write_markdown(grid: Grid, rows: list[dict[str, Any]], est: Estimates, path: Path) -> None:
    lines = [f"# {grid.title or grid.name}", ""]
    if grid.description:
        lines += [grid.description, ""]
    lines += [_setup_line(grid, rows), ""]
    for title, header, body in _tables(grid, est):
        lines += [f"## {title}", "", "| " + " | ".join(header) + " |",
                  "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(b.replace("|", "\\|") for b in row) + " |" for row in body]
        lines.append("")
    flagged = [(c.name, est.flags(c.name)) for c in grid.cells]
    if any(f for _, f in flagged):
        lines += ["## Flagged cells", "", "Runs that are byte-identical or share a training seed "
                  "are not independent measurements: these cells' intervals count them as one "
                  "where it matters (an exact bound over distinct episodes) and no verdict "
                  "should rest on them.", ""]
        lines += [f"- `{name}`: {'; '.join(f)}" for name, f in flagged if f]
        lines.append("")
    path.write_text("\n".join(lines))


def _episodes(run: Path) -> tuple[list[float], list[float], list[float]]:
    steps, raw, shaped = [], [], []
    for r in RunFolder(run).episode_rows():  # episodes.csv, or a release's episodes.csv.gz
        t, e, s = (_num(r.get(k)) for k in ("timesteps", "env_return", "shaped_return"))
        if t is not None and e is not None and s is not None:
            steps.append(t)
            raw.append(e)
            shaped.append(s)
    return steps, raw, shaped


def _smooth(ys: list[float], window: int = 5):
    import numpy as np

    y = np.asarray(ys, dtype=float)
    w = max(1, min(window, len(y)))
    return np.convolve(np.pad(y, (w - 1, 0), mode="edge"), np.ones(w) / w, mode="valid")


def _name(grid: Grid) -> str:
    return grid.title or grid.name


def _bars(ax, est: Estimates, metric: str) -> None:
    labels, means, below, above = [], [], [], []
    for c in est.grid.cells:
        iv = est.metric(c.name, metric)
        labels.append(c.label)
        means.append(iv.value if iv is not None else 0.0)
        below.append(max(0.0, iv.value - iv.low) if iv is not None else 0.0)
        above.append(max(0.0, iv.high - iv.value) if iv is not None else 0.0)
    xs = range(len(labels))
    ax.bar(xs, means, yerr=[below, above], capsize=3, color=[f"C{i % 10}" for i in xs])
    ax.set_xticks(list(xs))
    ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(METRICS[metric][1], fontsize=8)
    ax.grid(axis="y", alpha=0.3)


def plot_learning_curves(grid: Grid, out: Path, path: Path) -> None:
    """Raw and shaped episode return against training steps, mean ± std over seeds."""
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for i, c in enumerate(grid.cells):
        curves = [_episodes(run_dir(out, c.name, s)) for s in c.seeds(grid.seeds)
                  if RunFolder(run_dir(out, c.name, s)).is_evaluated()]
        curves = [cv for cv in curves if cv[0]]
        if not curves:
            continue
        for ax, k in zip(axes, (1, 2), strict=True):
            color = f"C{i % 10}"
            lo = max(cv[0][0] for cv in curves)
            hi = min(cv[0][-1] for cv in curves)
            if len(curves) > 1 and hi > lo:
                xs = np.linspace(lo, hi, 60)
                ys = np.array([np.interp(xs, cv[0], _smooth(cv[k])) for cv in curves])
                ax.plot(xs, ys.mean(0), color=color, label=c.label)
                ax.fill_between(xs, ys.mean(0) - ys.std(0), ys.mean(0) + ys.std(0),
                                color=color, alpha=0.2)
            else:
                for j, cv in enumerate(curves):
                    ax.plot(cv[0], _smooth(cv[k]), color=color, marker=".",
                            label=c.label if j == 0 else None)
    for ax, what in zip(axes, ("raw (env) return", "shaped return"), strict=True):
        ax.set_xlabel("training steps [env steps]")
        ax.set_ylabel(f"{what} [reward per episode]")
        ax.set_title(f"{what}, moving average of 5 episodes", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{_name(grid)} — learning curves, mean ± std over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_eval_reward(grid: Grid, est: Estimates, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(grid.cells) + 2), 4.2))
    _bars(ax, est, "mean_env_reward")
    ax.set_title(f"{_name(grid)}\nevaluation return on the unshaped env\n({grid.episodes} "
                 f"episodes per run; mean over seeds, {stats.CONFIDENCE:.0%} bootstrap interval)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_behaviour(grid: Grid, est: Estimates, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(max(10, 0.9 * len(grid.cells) * 3), 7))
    for ax, m in zip(axes.flat, BEHAVIOUR_METRICS, strict=True):
        _bars(ax, est, m)
        ax.set_title(METRICS[m][0], fontsize=10)
    fig.suptitle(f"{_name(grid)} — driving behaviour in evaluation, mean over seeds with its "
                 f"{stats.CONFIDENCE:.0%} bootstrap interval (collision rate: over all episodes)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_intervals(grid: Grid, est: Estimates, path: Path) -> None:
    """rliable's interval-estimates plot: IQM and mean return, collision rate, and probability
    of improvement over the reference cell, one row per cell with runs."""
    import matplotlib.pyplot as plt
    import numpy as np
    from rliable import plot_utils

    cells = [c for c in grid.cells if est.rows.get(c.name)]
    names = [RETURN_IQM, "eval return (mean)", "collision rate", poi_header(grid)]
    point, interval = {}, {}
    for c in cells:
        ivs = [est.iqm(c.name), est.metric(c.name, "mean_env_reward"),
               est.metric(c.name, "collision_rate"), est.improvement(c.name)]
        point[c.label] = np.array([iv.value if iv else np.nan for iv in ivs])
        interval[c.label] = np.array([[iv.low if iv else np.nan for iv in ivs],
                                      [iv.high if iv else np.nan for iv in ivs]])
    fig, axes = plot_utils.plot_interval_estimates(
        point, interval, metric_names=names, algorithms=[c.label for c in cells],
        colors={c.label: f"C{i % 10}" for i, c in enumerate(cells)},
        subfigure_width=3.6, row_height=max(0.5, 1.8 / max(1, len(cells))), xlabel="")
    for ax in np.atleast_1d(axes):
        ax.title.set_fontsize("medium")
        ax.tick_params(labelsize="small")
    np.atleast_1d(axes)[0].tick_params(axis="y", labelsize="medium")
    fig.suptitle(f"{_name(grid)}: {grid.episodes} evaluation episodes per run, seeds "
                 f"{eval_seeds(grid.eval_seed, grid.episodes)}; point estimate (line) and its "
                 f"{stats.CONFIDENCE:.0%} stratified bootstrap interval (bar)",
                 y=1.0 + 0.25 / max(1, len(cells)), fontsize="medium")
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def make_figures(grid: Grid, est: Estimates, out: Path) -> list[tuple[Path, str]]:
    """The grid's figures as PNG under ``figures/``; (path, caption) each."""
    import matplotlib

    matplotlib.use("Agg")
    folder = out / "figures"
    folder.mkdir(exist_ok=True)
    made = []
    if "learning_curves" in grid.figures:
        plot_learning_curves(grid, out, folder / "learning_curves.png")
        made.append((folder / "learning_curves.png",
                     "Raw (env) and shaped return per training episode against training steps."))
    if "eval_reward" in grid.figures:
        plot_eval_reward(grid, est, folder / "eval_reward.png")
        made.append((folder / "eval_reward.png", "Evaluation return per agent on the unshaped env."))
    if "behaviour" in grid.figures:
        plot_behaviour(grid, est, folder / "behaviour.png")
        made.append((folder / "behaviour.png", "Behaviour metrics per agent in evaluation."))
    if "intervals" in grid.figures:
        plot_intervals(grid, est, folder / "intervals.png")
        made.append((folder / "intervals.png",
                     f"Interval estimates per agent (rliable): IQM and mean evaluation return, "
                     f"collision rate over all episodes, probability of improvement over "
                     f"{references_note(grid)}."))
    return made


def render_cell_video(run: Path, seed: int) -> Path:
    """The first evaluation episode of a run as ``eval_video.mp4`` (``.gif`` without ffmpeg)."""
    folder = RunFolder(Path(run)).require()
    return record_episode(folder, seed, folder.path / VIDEO_STEM)


def cell_videos(grid: Grid, out: Path, render: bool,
                log: Callable[[str], None]) -> list[tuple[Path, str]]:
    """One evaluation video per cell, from its first finished seed; rendered if missing."""
    videos = []
    for c in grid.cells:
        seed = next((s for s in c.seeds(grid.seeds)
                     if RunFolder(run_dir(out, c.name, s)).is_finished()),
                    None)
        if seed is None:
            continue
        run = run_dir(out, c.name, seed)
        video = find_video(run)
        if video is None and render:
            try:
                video = render_cell_video(run, grid.eval_seed)
            except Exception as e:  # noqa: BLE001  (the report goes on without that video)
                log(f"video of {c.name} seed {seed} failed: {type(e).__name__}: {e}")
        if video is not None:
            videos.append((video, f"{c.label} (seed {seed}, evaluation episode seed {grid.eval_seed})"))
    return videos


def _rel(path: Path, out: Path) -> str:
    return quote(Path(os.path.relpath(path, out)).as_posix())


# Marks <body data-loaded="true"> once every image decoded and every video has a frame,
# "partial" with data-failed="<srcs>" if some failed, so a headless browser can check the page.
_LOAD_CHECK = """<script>
(function () {
  function settled(el) {
    if (el.tagName === "IMG") return el.complete;
    return el.readyState >= 2 || el.error !== null || el.networkState === 3;
  }
  function ok(el) {
    if (el.tagName === "IMG") return el.complete && el.naturalWidth > 0;
    return el.readyState >= 2 && el.error === null;
  }
  function check() {
    var media = Array.prototype.slice.call(document.querySelectorAll("img, video"));
    if (!media.every(settled)) { setTimeout(check, 50); return; }
    var failed = media.filter(function (el) { return !ok(el); })
      .map(function (el) { return el.getAttribute("src"); });
    document.body.setAttribute("data-media", String(media.length));
    document.body.setAttribute("data-failed", failed.join(" "));
    document.body.setAttribute("data-loaded", failed.length ? "partial" : "true");
  }
  window.addEventListener("load", check);
})();
</script>"""

_STYLE = """<style>
body { font-family: system-ui, sans-serif; margin: 2rem auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 0.9rem; }
th, td { border: 1px solid #ccc; padding: 0.3rem 0.6rem; text-align: right; }
td { white-space: nowrap; }
th:first-child, td:first-child, th:nth-child(2), td:nth-child(2) { text-align: left; }
figure { margin: 1rem 0; }
img { max-width: 100%; }
.videos { display: grid; grid-template-columns: repeat(auto-fill, minmax(520px, 1fr)); gap: 1rem; }
.videos video, .videos img { width: 100%; image-rendering: pixelated; }
figcaption { font-size: 0.85rem; color: #555; }
</style>"""


def write_html(grid: Grid, rows: list[dict[str, Any]], est: Estimates,
               figures: list[tuple[Path, str]], videos: list[tuple[Path, str]], out: Path,
               path: Path) -> None:
    e = html.escape
    parts = ["<!doctype html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{e(grid.title or grid.name)}</title>", _STYLE, "</head><body>",
             f"<h1>{e(grid.title or grid.name)}</h1>"]
    if grid.description:
        parts.append(f"<p>{e(grid.description)}</p>")
    parts.append(f"<p>{e(_setup_line(grid, rows))}</p>")
    for title, header, body in _tables(grid, est):
        parts.append(f"<h2>{e(title)}</h2><table><thead><tr>"
                     + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr></thead><tbody>")
        parts += ["<tr>" + "".join(f"<td>{e(v)}</td>" for v in row) + "</tr>" for row in body]
        parts.append("</tbody></table>")
    if figures:
        parts.append("<h2>Figures</h2>")
        for fig, caption in figures:
            parts.append(f'<figure><img src="{_rel(fig, out)}" alt="{e(caption)}">'
                         f"<figcaption>{e(caption)}</figcaption></figure>")
    if videos:
        parts.append('<h2>Evaluation episodes</h2><div class="videos">')
        for video, caption in videos:
            src = _rel(video, out)
            media = (f'<img src="{src}" alt="{e(caption)}">' if video.suffix == ".gif" else
                     f'<video src="{src}" controls muted loop autoplay playsinline preload="auto">'
                     "</video>")
            parts.append(f"<figure>{media}<figcaption>{e(caption)}</figcaption></figure>")
        parts.append("</div>")
    parts.append('<p>Data: <a href="results.csv">results.csv</a> (one row per cell and seed), '
                 '<a href="stats.csv">stats.csv</a> (one row per cell: estimates and intervals), '
                 '<a href="results.md">results.md</a>, <a href="grid.yml">grid.yml</a>; every '
                 "evaluation episode is in its run's eval.json.</p>")
    parts += [_LOAD_CHECK, "</body></html>"]
    path.write_text("\n".join(parts))


def build_report(out: Path, video: bool = True, log: Callable[[str], None] = print) -> Path:
    """results.csv, stats.csv, results.md, figures/ and report.html from the finished runs in
    ``out``."""
    out = Path(out)
    grid = load_experiment(out)
    require_matplotlib()
    rows = collect_rows(grid, out)
    est = Estimates(grid, out, rows)
    write_csv(rows, out / "results.csv")
    write_stats_csv(est, out / "stats.csv")
    write_markdown(grid, rows, est, out / "results.md")
    figures = make_figures(grid, est, out) if rows else []
    videos = cell_videos(grid, out, video, log)
    write_html(grid, rows, est, figures, videos, out, out / "report.html")
    return out / "report.html"
