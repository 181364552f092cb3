"""The grid schema: a YAML file of cells x seeds, parsed and checked, and where each run lives.

A grid is a YAML file (the named ones ship in ``experiments/``). Each cell is a set of
``TrainConfig`` fields; a cell's ``sweep`` expands it into one cell per value combination.
Every cell runs once per seed into ``<out>/cells/<cell>__seed<k>/``; a run folder with
``model.zip`` and ``eval.json`` is finished and skipped by a rerun. Each run is evaluated on
``episodes:`` episodes from ``eval_seed:`` (default: the protocol of ``offline_llmrl.evaluation``,
50 episodes from ``EVAL_SEED``); ``reference:`` names the cell every other is compared with
(probability of improvement; default: the first cell).
"""

from __future__ import annotations

import copy
import itertools
import re
from dataclasses import asdict, dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

import yaml

from offline_llmrl.backends import LLM_BACKENDS, NONE
from offline_llmrl.config import LLMConfig, TrainConfig, default_prompt
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.evaluation import EVAL_EPISODES, EVAL_SEED, check_held_out
from offline_llmrl.fastsim import check_sim
from offline_llmrl.paths import data_dir

GRID_SUFFIXES = (".yml", ".yaml")
FIGURES = ("learning_curves", "eval_reward", "behaviour", "intervals")
ALGO_NAMES = ("dqn", "ppo")
VIDEO_STEM = "eval_video"
# Metric -> (table header, axis label with unit).
METRICS: dict[str, tuple[str, str]] = {
    "mean_env_reward": ("eval return", "evaluation return [env reward per episode]"),
    "collision_rate": ("collision rate", "collision rate [share of episodes]"),
    "mean_speed": ("speed [m/s]", "mean speed [m/s]"),
    "lane_changes_per_episode": ("lane changes / episode", "lane changes [per episode]"),
    "mean_time_headway": ("time headway [s]", "mean time headway [s]"),
    "share_headway_under_1s": ("headway < 1 s", "time at headway < 1 s [share of steps]"),
    "rules_agreement": ("rules agreement",
                        "agreement with the rules driver of the run's style [share of steps]"),
    "mean_episode_length": ("episode length [steps]", "evaluation episode length [steps]"),
    "last20_env_return": ("train env return", "training env return, last 20 episodes"),
    "last20_shaped_return": ("train shaped return", "training shaped return, last 20 episodes"),
    "train_wall_s": ("train time [s]", "training wall time [s]"),
    # a grid with `judges:`: the same evaluation episodes judged under its objective
    "yes_rate_rules": ("Yes (rules judge)", "judged Yes by the rules judge [share of episodes]"),
    "yes_rate_llama": ("Yes (bundled judge)",
                       "judged Yes by the bundled judge [share of episodes]"),
    "lane_changes_per_min": ("lane changes / min", "lane changes [per minute driven]"),
    # a scenario's own success (offline_llmrl.junction.success): merge passed, roundabout
    # left by an exit, intersection crossed, exit taken
    "success_rate": ("success", "scenario success [share of episodes]"),
}
DEFAULT_METRICS = ("mean_env_reward", "collision_rate", "mean_speed", "lane_changes_per_episode",
                   "mean_time_headway", "rules_agreement")
BEHAVIOUR_METRICS = ("lane_changes_per_episode", "mean_time_headway", "share_headway_under_1s",
                     "mean_speed", "collision_rate", "rules_agreement")
# metric names of older grid files: the same column under its old name
METRIC_ALIASES = {"llm_agreement": "rules_agreement"}

_GRID_KEYS = {"name", "title", "description", "seeds", "episodes", "eval_seed", "defaults",
              "hyperparams", "cells", "tables", "figures", "video", "judges", "reference",
              "equivalence"}
# what an ``equivalence:`` block may bound: the return IQM of runs, and the rates over episodes
EQUIVALENCE_METRICS = ("return_iqm", "collision_rate", "lane_changes_per_episode")
_CELL_META = {"name", "label", "sweep", "hyperparams", "max_seeds", "reference"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class ExperimentError(OfflineLLMRLError):
    """A grid that cannot run or a folder that is not an experiment; one line names the fix."""


_RUN_KEYS = ("seed", "progress_bar")  # set per run by the grid, not by its cells


def _nest(raw: dict[str, Any], where: str) -> dict[str, Any]:
    """A cell's (or the defaults') settings in ``TrainConfig``'s nested layout."""
    bad = [k for k in _RUN_KEYS if k in raw]
    if bad:
        raise ExperimentError(f"{where}: {bad[0]!r} is set by the grid, not by a cell")
    try:
        return TrainConfig.nest(raw, where)
    except OfflineLLMRLError as e:
        raise ExperimentError(str(e)) from None


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``; the reward and llm sections are merged key by key."""
    out = copy.deepcopy(base)
    for k, v in copy.deepcopy(top).items():
        out[k] = {**out.get(k, {}), **v} if k in ("reward", "llm") else v
    return out


@dataclass
class Cell:
    """One agent of a grid: a name, a label for tables and the ``TrainConfig`` fields but seed."""

    name: str
    label: str
    config: dict[str, Any]
    max_seeds: int | None = None  # run only the first N of the grid's seeds (a screening cell)
    reference: str | None = None  # the cell this one is compared with; None: the grid's

    def seeds(self, grid_seeds: list[int]) -> list[int]:
        return list(grid_seeds[: self.max_seeds] if self.max_seeds else grid_seeds)


@dataclass
class Table:
    title: str
    cells: list[str]
    metrics: list[str]


@dataclass
class Grid:
    name: str
    title: str
    description: str
    seeds: list[int]
    episodes: int
    eval_seed: int
    cells: list[Cell]
    tables: list[Table]
    figures: list[str] = field(default_factory=lambda: list(FIGURES))
    video: bool = True
    source: str = ""
    judges: dict[str, Any] | None = None  # {objective, by: [judge, ...]}: verdicts at evaluation
    reference: str | None = None  # the cell the others are compared with; None: the first
    # pre-registered equivalence tests: {confidence, margins: {metric: m}, pairs: [[X, Y], ...]}
    equivalence: dict[str, Any] | None = None

    @property
    def reference_cell(self) -> Cell:
        return next((c for c in self.cells if c.name == self.reference), self.cells[0])

    def reference_of(self, cell: str) -> Cell:
        """The cell ``cell`` is compared with: its own ``reference:``, else the grid's."""
        own = next((c.reference for c in self.cells if c.name == cell), None)
        return next((c for c in self.cells if c.name == own), self.reference_cell)

    @property
    def one_reference(self) -> bool:
        """Whether every cell is compared with the same cell (the grid's reference)."""
        return len({self.reference_of(c.name).name for c in self.cells}) == 1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Grid:
        d = dict(d)
        d["cells"] = [Cell(**c) for c in d["cells"]]
        d["tables"] = [Table(**t) for t in d["tables"]]
        return cls(**d)

    def table_cells(self, table: Table) -> list[Cell]:
        """The grid's cells a table names, in grid order."""
        return match_cells(self.cells, table.cells)


def match_cells(cells: list[Cell], patterns: list[str]) -> list[Cell]:
    """Cells whose name matches one of the shell-style patterns (``combined-c*``)."""
    return [c for c in cells if any(fnmatchcase(c.name, p) for p in patterns)]


def grid_names() -> list[str]:
    """The grids shipped with the package."""
    root = data_dir("experiments")
    return sorted(p.stem for p in root.iterdir() if p.suffix in GRID_SUFFIXES)


def grid_file(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix in GRID_SUFFIXES or path.is_file():
        if not path.is_file():
            raise ExperimentError(f"grid file {path} not found; named grids: {', '.join(grid_names())}")
        return path
    root = data_dir("experiments")
    for suffix in GRID_SUFFIXES:
        if (root / f"{name_or_path}{suffix}").is_file():
            return root / f"{name_or_path}{suffix}"
    raise ExperimentError(f"unknown grid {str(name_or_path)!r}; choose one of "
                          f"{', '.join(grid_names())} or give a .yml/.yaml file")


def split_hyperparams(spec: dict[str, Any] | None, algo: str) -> dict[str, Any]:
    """A ``hyperparams:`` mapping for one algo: common keys, then the ``dqn:``/``ppo:`` entry."""
    spec = spec or {}
    out = {k: copy.deepcopy(v) for k, v in spec.items() if k not in ALGO_NAMES}
    out.update(copy.deepcopy(spec.get(algo) or {}))
    return out


def _fmt_value(v: Any) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def _set_dotted(cfg: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = cfg
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ExperimentError(f"sweep key {key!r}: {p!r} is not a mapping")
    node[parts[-1]] = value


def _expand(raw: dict[str, Any], where: str) -> list[tuple[str, str, dict[str, Any], dict]]:
    """A cell entry as (name, label, config, hyperparams) tuples, one per sweep combination."""
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise ExperimentError(f"{where}: every cell needs a `name:`")
    label = str(raw.get("label", name))
    config = {k: copy.deepcopy(v) for k, v in raw.items() if k not in _CELL_META}
    hp = raw.get("hyperparams") or {}
    sweep = raw.get("sweep") or {}
    if not isinstance(sweep, dict) or not all(isinstance(v, list) and v for v in sweep.values()):
        raise ExperimentError(f"{where}: cell {name}: `sweep:` maps a field to a list of values")
    if not sweep:
        return [(name, label, config, hp)]
    keys = list(sweep)
    out = []
    for values in itertools.product(*(sweep[k] for k in keys)):
        short = {k.split(".")[-1]: _fmt_value(v) for k, v in zip(keys, values, strict=True)}
        cfg = copy.deepcopy(config)
        for k, v in zip(keys, values, strict=True):
            _set_dotted(cfg, k, v)
        try:
            n = name.format(**short) if "{" in name else \
                name + "-" + "-".join(f"{k}{v}" for k, v in short.items())
            lab = label.format(**short) if "{" in label else \
                label + " (" + ", ".join(f"{k}={v}" for k, v in short.items()) + ")"
        except (KeyError, IndexError, ValueError) as e:
            raise ExperimentError(f"{where}: cell {name}: placeholder {e} is not a sweep key "
                                  f"(sweep keys: {', '.join(short)})") from None
        out.append((n, lab, cfg, hp))
    return out


def parse_equivalence(raw: Any, names: list[str], source: str) -> dict[str, Any] | None:
    """An ``equivalence:`` block: margins stated before the runs, the pairs they judge, and the
    confidence of the difference's interval (0.90: two one-sided tests at 0.05)."""
    if raw is None:
        return None
    where = f"{source}: equivalence"
    if not isinstance(raw, dict) or set(raw) - {"confidence", "margins", "pairs", "min_runs"}:
        raise ExperimentError(f"{where}: a mapping of confidence, margins, pairs and min_runs")
    conf = raw.get("confidence", 0.90)
    if isinstance(conf, bool) or not isinstance(conf, (int, float)) or not 0.5 <= conf < 1:
        raise ExperimentError(f"{where}: confidence must be in [0.5, 1), got {conf!r}")
    margins = raw.get("margins")
    if not isinstance(margins, dict) or not margins:
        raise ExperimentError(f"{where}: margins maps a metric to its margin, e.g. return_iqm: 1.0")
    for k, v in margins.items():
        if k not in EQUIVALENCE_METRICS:
            raise ExperimentError(f"{where}: margins: unknown metric {k!r}; choose from "
                                  f"{', '.join(EQUIVALENCE_METRICS)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v <= 0:
            raise ExperimentError(f"{where}: margins: {k} must be a positive number, got {v!r}")
    pairs = raw.get("pairs")
    if (not isinstance(pairs, list) or not pairs
            or not all(isinstance(p, list) and len(p) == 2 for p in pairs)):
        raise ExperimentError(f"{where}: pairs is a list of [X, Y] cell names")
    for x, y in pairs:
        for c in (x, y):
            if c not in names:
                raise ExperimentError(f"{where}: pairs: no cell is named {c!r}; cells: "
                                      f"{', '.join(names)}")
    min_runs = raw.get("min_runs", 10)
    if isinstance(min_runs, bool) or not isinstance(min_runs, int) or min_runs < 2:
        raise ExperimentError(f"{where}: min_runs must be a whole number, at least 2")
    return {"confidence": float(conf), "margins": {k: float(v) for k, v in margins.items()},
            "pairs": [[str(x), str(y)] for x, y in pairs], "min_runs": min_runs}


def parse_grid(data: Any, source: str = "<grid>") -> Grid:
    """A grid from its YAML mapping; errors name the file, the cell and the valid choices."""
    if not isinstance(data, dict):
        raise ExperimentError(f"{source}:1: a grid is a mapping with `cells:`")
    unknown = set(data) - _GRID_KEYS
    if unknown:
        raise ExperimentError(f"{source}: unknown key {sorted(unknown)[0]!r}; "
                              f"valid keys: {', '.join(sorted(_GRID_KEYS))}")
    defaults = _nest(dict(data.get("defaults") or {}), f"{source}: defaults")
    grid_hp = data.get("hyperparams") or {}
    raw_cells = data.get("cells") or []
    if not isinstance(raw_cells, list) or not raw_cells:
        raise ExperimentError(f"{source}: `cells:` must be a non-empty list")
    cells: list[Cell] = []
    for i, raw in enumerate(raw_cells):
        where = f"{source}: cells[{i}]"
        if not isinstance(raw, dict):
            raise ExperimentError(f"{where}: a cell is a mapping of TrainConfig fields")
        max_seeds = raw.get("max_seeds")
        if max_seeds is not None and (isinstance(max_seeds, bool) or not isinstance(max_seeds, int)
                                      or max_seeds < 1):
            raise ExperimentError(f"{where}: max_seeds must be a whole number of seeds, at least 1, "
                                  f"got {max_seeds!r}")
        for name, label, cfg, hp in _expand(raw, where):
            full = _merge(defaults, _nest(cfg, f"{where} ({name})"))
            algo = str(full.get("algo", "dqn"))
            # defaults: hyperparams, then the grid's hyperparams:, then the cell's own
            full["hyperparams"] = {**split_hyperparams(full.get("hyperparams") or {}, algo),
                                   **split_hyperparams(grid_hp, algo),
                                   **split_hyperparams(hp, algo)}
            full.setdefault("checkpoint_every", 0)
            # a killed grid run trains again from scratch: no replay buffer to resume from
            full.setdefault("save_replay_buffer", False)
            if not _NAME.match(name):
                raise ExperimentError(f"{where}: cell name {name!r} must be letters, digits, . _ -")
            cells.append(Cell(name=name, label=label, config=full, max_seeds=max_seeds,
                              reference=raw.get("reference")))
    names = [c.name for c in cells]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise ExperimentError(f"{source}: two cells are named {dup!r}; cell names must be unique")
    for c in cells:
        if c.reference is not None and c.reference not in names:
            raise ExperimentError(f"{source}: cell {c.name}: reference: no cell is named "
                                  f"{c.reference!r}; cells: {', '.join(names)}")
    tables = []
    for j, t in enumerate(data.get("tables") or [{"title": data.get("title", "results")}]):
        metrics = [METRIC_ALIASES.get(m, m) for m in (t.get("metrics") or DEFAULT_METRICS)]
        bad_m = [m for m in metrics if m not in METRICS]
        if bad_m:
            raise ExperimentError(f"{source}: tables[{j}]: unknown metric {bad_m[0]!r}; "
                                  f"choose from {', '.join(METRICS)}")
        table = Table(title=str(t.get("title", f"table {j + 1}")),
                      cells=[str(c) for c in (t.get("cells") or ["*"])], metrics=metrics)
        if not match_cells(cells, table.cells):
            raise ExperimentError(f"{source}: tables[{j}]: no cell matches {table.cells}; "
                                  f"cells: {', '.join(names)}")
        tables.append(table)
    figures = list(data.get("figures") or FIGURES)
    bad_f = [f for f in figures if f not in FIGURES]
    if bad_f:
        raise ExperimentError(f"{source}: unknown figure {bad_f[0]!r}; choose from {', '.join(FIGURES)}")
    seeds = data.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
        raise ExperimentError(f"{source}: `seeds:` must be a non-empty list of integers")
    judges = data.get("judges")
    if judges is not None:
        from offline_llmrl.rewards.judges import JUDGES
        from offline_llmrl.rewards.objectives import Objective

        if not isinstance(judges, dict) or set(judges) - {"objective", "by"}:
            raise ExperimentError(f"{source}: `judges:` maps objective: NAME and by: [rules, llama]")
        by = judges.get("by") or ["rules"]
        bad_j = [j for j in by if j not in JUDGES]
        if bad_j:
            raise ExperimentError(f"{source}: judges: unknown judge {bad_j[0]!r}; choose from "
                                  f"{', '.join(JUDGES)}")
        try:
            Objective.load(judges.get("objective", "conservative"))
        except OfflineLLMRLError as e:
            raise ExperimentError(f"{source}: judges: {e}") from None
        judges = {"objective": str(judges.get("objective", "conservative")),
                  "by": ["rules", *(j for j in by if j != "rules")]}
    reference = data.get("reference")
    if reference is not None and reference not in names:
        raise ExperimentError(f"{source}: reference: no cell is named {reference!r}; "
                              f"cells: {', '.join(names)}")
    equivalence = parse_equivalence(data.get("equivalence"), names, source)
    episodes, eval_seed = data.get("episodes", EVAL_EPISODES), data.get("eval_seed", EVAL_SEED)
    for key, v, least in (("episodes", episodes, 1), ("eval_seed", eval_seed, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < least:
            raise ExperimentError(f"{source}: `{key}:` must be a whole number, at least {least}, "
                                  f"got {v!r}")
    return Grid(name=str(data.get("name", Path(source).stem)), title=str(data.get("title", "")),
                description=str(data.get("description", "")).strip(), seeds=list(seeds),
                episodes=episodes, eval_seed=eval_seed,
                cells=cells, tables=tables, figures=figures, video=bool(data.get("video", True)),
                source=source, judges=judges, reference=reference, equivalence=equivalence)


def load_grid(name_or_path: str | Path) -> Grid:
    """A named grid (``rq1``) or a YAML file."""
    path = grid_file(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f":{mark.line + 1}" if mark else ""
        raise ExperimentError(f"{path}{line}: not valid YAML ({getattr(e, 'problem', e)})") from None
    return parse_grid(data, str(path))


def override(grid: Grid, backend: str | None = None, timesteps: int | None = None,
             seeds: list[int] | None = None, episodes: int | None = None,
             hyperparams: dict[str, Any] | None = None,
             backend_options: dict[str, Any] | None = None, video: bool | None = None,
             sim: str | None = None) -> Grid:
    """A copy with command-line overrides; ``backend`` replaces it only in cells that use an LLM;
    ``sim`` (what trains) replaces every cell's ``sim:``."""
    g = copy.deepcopy(grid)
    if sim is not None:
        check_sim(sim)
    if timesteps is not None and timesteps <= 0:
        raise ExperimentError(f"--timesteps must be a positive number of steps, got {timesteps}")
    if episodes is not None and episodes <= 0:
        raise ExperimentError(f"--episodes must be positive, got {episodes}")
    for c in g.cells:
        llm = c.config.setdefault("llm", {})
        uses_llm = llm.get("backend", LLMConfig.backend) != NONE
        if backend is not None and uses_llm:
            llm["backend"] = backend
            # a cell that names no prompt gets the one the backend's model reads, as in `train`
            opts = {**llm.get("options", {}), **(backend_options or {})}
            llm.setdefault("prompt", default_prompt(None, backend, opts.get("model"),
                                                    opts.get("adapter")))
        # a model's options reach only the cells that run a model, not the rules teacher's
        if backend_options and llm.get("backend", LLMConfig.backend) in LLM_BACKENDS:
            llm["options"] = {**llm.get("options", {}), **backend_options}
        if timesteps is not None:
            c.config["timesteps"] = timesteps
        if sim is not None:
            c.config["sim"] = sim
        if hyperparams:
            algo = str(c.config.get("algo", "dqn"))
            c.config["hyperparams"] = {**c.config.get("hyperparams", {}),
                                       **split_hyperparams(hyperparams, algo)}
    if seeds is not None:
        if not seeds:
            raise ExperimentError("--seeds needs at least one seed, e.g. --seeds 0,1,2")
        g.seeds = list(seeds)
    if episodes is not None:
        g.episodes = episodes
    if video is not None:
        g.video = video
    return g


def run_name(cell: str, seed: int) -> str:
    return f"{cell}__seed{seed}"


def run_dir(out: Path, cell: str, seed: int) -> Path:
    return Path(out) / "cells" / run_name(cell, seed)


def find_video(run: Path) -> Path | None:
    """The run's evaluation video (mp4 before gif), or None before one is rendered."""
    for suffix in (".mp4", ".gif"):
        if (Path(run) / f"{VIDEO_STEM}{suffix}").is_file():
            return Path(run) / f"{VIDEO_STEM}{suffix}"
    return None


def train_config(cell: Cell, seed: int) -> TrainConfig:
    """The cell's ``TrainConfig`` for one seed (no progress bar in grids)."""
    return TrainConfig.from_dict({**cell.config, "seed": seed, "progress_bar": False},
                                 where=f"cell {cell.name}")


def validate(grid: Grid) -> None:
    """Every cell's config is valid (algo, backend, reward, prompt, every env setting on the
    sim that trains it and the one that evaluates it), its hyperparameters are ones SB3 takes
    and let a DQN learn within its timesteps, and it trains on seeds outside the evaluation
    seeds: the whole grid is refused in one line naming the first bad cell, before any run."""
    from offline_llmrl.hyperparams import check_learning_starts
    from offline_llmrl.training import hyperparams as run_hyperparams

    for c in grid.cells:
        try:
            cfg = train_config(c, grid.seeds[0])
            cfg.validate()
            hp = run_hyperparams(cfg.algo, cfg.env_id, cfg.hyperparams,
                                 cfg.reward.spec.per == "episode")
            check_learning_starts(hp, cfg.timesteps, where="hyperparams")
            for seed in c.seeds(grid.seeds):
                check_held_out(seed, cfg.n_envs, grid.eval_seed, grid.episodes, what="the grid")
        except OfflineLLMRLError as e:
            raise ExperimentError(f"{grid.source}: cell {c.name}: {str(e).splitlines()[0]}") from None


def load_experiment(out: Path) -> Grid:
    """The grid an experiment folder was run with (its ``grid.yml``)."""
    path = Path(out) / "grid.yml"
    if not path.is_file():
        raise ExperimentError(f"{out} is not an experiment folder (no grid.yml); "
                              f"make one with `offline-llmrl experiment rq1 --out {out}`")
    return Grid.from_dict(yaml.safe_load(path.read_text()))


def parse_seeds(text: str) -> list[int]:
    """``0,1,2`` or a range ``0-4``."""
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",") if p.strip()):
            lo, sep, hi = part.partition("-")
            seeds += list(range(int(lo), int(hi) + 1)) if sep else [int(part)]
    except ValueError:
        seeds = []
    if not seeds:
        raise ExperimentError(f"--seeds takes integers like 0,1,2 or 0-4, got {text!r}")
    return seeds
