"""Experiment grids: cells x seeds of train-then-evaluate runs, resumable, local or on Ray.

A grid is a YAML file (the named ones ship in ``experiments/``). Each cell is a set of
``TrainConfig`` fields; a cell's ``sweep`` expands it into one cell per value combination.
Every cell runs once per seed into ``<out>/cells/<cell>__seed<k>/``; a run folder with
``model.zip`` and ``eval.json`` is finished and skipped by a rerun.
"""

from __future__ import annotations

import copy
import itertools
import json
import os
import re
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from fnmatch import fnmatchcase
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from offline_llmrl.paths import data_dir

if TYPE_CHECKING:
    from offline_llmrl.train import TrainConfig

GRID_SUFFIXES = (".yml", ".yaml")
EXECUTORS = ("local", "ray")
FIGURES = ("learning_curves", "eval_reward", "behaviour")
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
    "llm_agreement": ("LLM agreement", "agreement with the rules ranking [share of steps]"),
    "mean_episode_length": ("episode length [steps]", "evaluation episode length [steps]"),
    "last20_env_return": ("train env return", "training env return, last 20 episodes"),
    "last20_shaped_return": ("train shaped return", "training shaped return, last 20 episodes"),
    "train_wall_s": ("train time [s]", "training wall time [s]"),
}
DEFAULT_METRICS = ("mean_env_reward", "collision_rate", "mean_speed", "lane_changes_per_episode",
                   "mean_time_headway", "llm_agreement")
BEHAVIOUR_METRICS = ("lane_changes_per_episode", "mean_time_headway", "share_headway_under_1s",
                     "mean_speed", "collision_rate", "llm_agreement")

_GRID_KEYS = {"name", "title", "description", "seeds", "episodes", "eval_seed", "defaults",
              "hyperparams", "cells", "tables", "figures", "video"}
_CELL_META = {"name", "label", "sweep", "hyperparams"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class ExperimentError(ValueError):
    """A grid that cannot run or a folder that is not an experiment; one line names the fix."""


def _config_fields() -> set[str]:
    from offline_llmrl.train import TrainConfig

    return {f.name for f in fields(TrainConfig)} - {"seed", "progress_bar", "hyperparams"}


@dataclass
class Cell:
    """One agent of a grid: a name, a label for tables and the ``TrainConfig`` fields but seed."""

    name: str
    label: str
    config: dict[str, Any]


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


def parse_grid(data: Any, source: str = "<grid>") -> Grid:
    """A grid from its YAML mapping; errors name the file, the cell and the valid choices."""
    if not isinstance(data, dict):
        raise ExperimentError(f"{source}:1: a grid is a mapping with `cells:`")
    unknown = set(data) - _GRID_KEYS
    if unknown:
        raise ExperimentError(f"{source}: unknown key {sorted(unknown)[0]!r}; "
                              f"valid keys: {', '.join(sorted(_GRID_KEYS))}")
    valid = _config_fields()
    defaults = dict(data.get("defaults") or {})
    bad = set(defaults) - valid
    if bad:
        raise ExperimentError(f"{source}: defaults: unknown field {sorted(bad)[0]!r}; "
                              f"valid fields: {', '.join(sorted(valid))}")
    grid_hp = data.get("hyperparams") or {}
    raw_cells = data.get("cells") or []
    if not isinstance(raw_cells, list) or not raw_cells:
        raise ExperimentError(f"{source}: `cells:` must be a non-empty list")
    cells: list[Cell] = []
    for i, raw in enumerate(raw_cells):
        where = f"{source}: cells[{i}]"
        if not isinstance(raw, dict):
            raise ExperimentError(f"{where}: a cell is a mapping of TrainConfig fields")
        bad = set(raw) - valid - _CELL_META
        if bad:
            raise ExperimentError(f"{where}: unknown field {sorted(bad)[0]!r}; valid fields: "
                                  f"{', '.join(sorted(valid | _CELL_META))}")
        for name, label, cfg, hp in _expand(raw, where):
            full = {**copy.deepcopy(defaults), **cfg}
            algo = str(full.get("algo", "dqn"))
            full["hyperparams"] = {**split_hyperparams(grid_hp, algo), **split_hyperparams(hp, algo)}
            full.setdefault("checkpoint_every", 0)
            if not _NAME.match(name):
                raise ExperimentError(f"{where}: cell name {name!r} must be letters, digits, . _ -")
            cells.append(Cell(name=name, label=label, config=full))
    names = [c.name for c in cells]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise ExperimentError(f"{source}: two cells are named {dup!r}; cell names must be unique")
    tables = []
    for j, t in enumerate(data.get("tables") or [{"title": data.get("title", "results")}]):
        metrics = list(t.get("metrics") or DEFAULT_METRICS)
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
    return Grid(name=str(data.get("name", Path(source).stem)), title=str(data.get("title", "")),
                description=str(data.get("description", "")).strip(), seeds=list(seeds),
                episodes=int(data.get("episodes", 5)), eval_seed=int(data.get("eval_seed", 100)),
                cells=cells, tables=tables, figures=figures, video=bool(data.get("video", True)),
                source=source)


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
             backend_options: dict[str, Any] | None = None, video: bool | None = None) -> Grid:
    """A copy with command-line overrides; ``backend`` replaces it only in cells that use an LLM."""
    g = copy.deepcopy(grid)
    if timesteps is not None and timesteps <= 0:
        raise ExperimentError(f"--timesteps must be a positive number of steps, got {timesteps}")
    if episodes is not None and episodes <= 0:
        raise ExperimentError(f"--episodes must be positive, got {episodes}")
    for c in g.cells:
        uses_llm = c.config.get("backend", "rules") != "none"
        if backend is not None and uses_llm:
            c.config["backend"] = backend
        if backend_options and uses_llm:
            c.config["backend_options"] = {**c.config.get("backend_options", {}), **backend_options}
        if timesteps is not None:
            c.config["timesteps"] = timesteps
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


def train_config(cell: Cell, seed: int) -> TrainConfig:
    """The cell's ``TrainConfig`` for one seed (no progress bar in grids)."""
    from offline_llmrl.train import TrainConfig

    return TrainConfig(**copy.deepcopy(cell.config), seed=seed, progress_bar=False)


def validate(grid: Grid) -> None:
    """Every cell's config is valid (algo, backend, reward, prompt, env) before anything runs."""
    from offline_llmrl.backends import BackendError
    from offline_llmrl.env import EnvError
    from offline_llmrl.prompts import PromptError
    from offline_llmrl.train import RunError

    for c in grid.cells:
        try:
            train_config(c, grid.seeds[0]).validate()
        except (RunError, PromptError, EnvError, BackendError, TypeError) as e:
            raise ExperimentError(f"{grid.source}: cell {c.name}: {str(e).splitlines()[0]}") from None


def is_finished(run: Path) -> bool:
    """Trained and evaluated: ``model.zip`` and ``eval.json`` are there."""
    return (Path(run) / "model.zip").is_file() and (Path(run) / "eval.json").is_file()


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _comparable(cfg: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in cfg.items() if k not in ("progress_bar",)}


def run_status(run: Path, cfg: TrainConfig, episodes: int, eval_seed: int) -> str:
    """``done`` (skip), ``eval`` (trained, evaluate again) or ``train`` (from scratch)."""
    run = Path(run)
    if (run / "model.zip").is_file() and (run / "config.yml").is_file():
        saved = yaml.safe_load((run / "config.yml").read_text()) or {}
        want = _comparable(asdict(cfg))
        diff = [k for k in want if k in saved and saved[k] != want[k]]
        if diff:
            k = diff[0]
            raise ExperimentError(f"{run} was run with {k}={saved[k]!r}, the grid asks for "
                                  f"{want[k]!r}; pick a new --out or delete that folder")
    if is_finished(run):
        ev = _read_json(run / "eval.json") or {}
        if ev.get("episodes") == episodes and ev.get("eval_seed", eval_seed) == eval_seed:
            return "done"
        return "eval"
    summary = _read_json(run / "summary.json")
    if ((run / "model.zip").is_file() and summary is not None and not summary.get("interrupted")
            and int(summary.get("timesteps", 0)) >= cfg.timesteps):
        return "eval"
    return "train"


def render_cell_video(run: Path, seed: int) -> Path:
    """The first evaluation episode of a run as ``eval_video.mp4`` (``.gif`` without ffmpeg)."""
    from offline_llmrl.train import ALGOS, load_run
    from offline_llmrl.video import episode_frames, write_video

    cfg, model_file = load_run(run)
    model = ALGOS[cfg.algo].load(model_file, device="cpu")
    frames, fps, _ = episode_frames(lambda obs: int(model.predict(obs, deterministic=True)[0]),
                                    cfg.env_id, cfg.env_config, seed)
    return write_video(frames, Path(run) / VIDEO_STEM, fps)


def find_video(run: Path) -> Path | None:
    for suffix in (".mp4", ".gif"):
        if (Path(run) / f"{VIDEO_STEM}{suffix}").is_file():
            return Path(run) / f"{VIDEO_STEM}{suffix}"
    return None


def _cfg(task: dict[str, Any]) -> TrainConfig:
    from offline_llmrl.train import TrainConfig

    return TrainConfig(**task["config"])


def run_cell(task: dict[str, Any]) -> dict[str, Any]:
    """Train (unless trained), evaluate and, for a cell's first seed, record a video.

    Top level and plain-dict in, plain-dict out, so process pools and Ray can ship it.
    """
    from offline_llmrl.evaluate import evaluate
    from offline_llmrl.train import train

    if task.get("threads"):
        import torch

        torch.set_num_threads(int(task["threads"]))
    t0 = time.perf_counter()
    run = Path(task["run"])
    cfg = _cfg(task)
    status = run_status(run, cfg, task["episodes"], task["eval_seed"])
    result: dict[str, Any] = {"cell": task["cell"], "seed": task["seed"], "run": str(run),
                              "status": status, "video": None, "video_error": None}
    if status == "train":
        if run.exists():
            # An unfinished folder from a killed run; train() refuses a folder that holds files.
            shutil.rmtree(run)
        summary = train(cfg, run, argv=task.get("argv"))
        if summary.get("interrupted"):
            raise KeyboardInterrupt
    if status != "done":
        (run / "eval.json").unlink(missing_ok=True)
        ev = evaluate(run, task["episodes"], task["eval_seed"])
        ev.update(eval_seed=task["eval_seed"], cell=task["cell"], seed=task["seed"])
        tmp = run / "eval.json.tmp"
        tmp.write_text(json.dumps(ev, indent=2))
        # The rename is the finish mark: a killed evaluation leaves no eval.json behind.
        tmp.replace(run / "eval.json")
    ev = _read_json(run / "eval.json") or {}
    result["mean_env_reward"] = ev.get("mean_env_reward")
    if task.get("video") and find_video(run) is None:
        try:
            result["video"] = str(render_cell_video(run, task["eval_seed"]))
        except Exception as e:  # noqa: BLE001  (a missing video must not lose a trained cell)
            result["video_error"] = f"{type(e).__name__}: {e}"
    result["wall_s"] = round(time.perf_counter() - t0, 2)
    return result


def plan(grid: Grid, out: Path, argv: list[str] | None = None,
         threads: int | None = None) -> list[dict[str, Any]]:
    """One task per cell and seed, in grid order; seeds outermost so early results cover all cells."""
    out = Path(out).resolve()
    tasks = []
    for seed in grid.seeds:
        for c in grid.cells:
            cfg = train_config(c, seed)
            tasks.append({"grid": grid.name, "cell": c.name, "label": c.label, "seed": seed,
                          "run": str(run_dir(out, c.name, seed)), "config": asdict(cfg),
                          "episodes": grid.episodes, "eval_seed": grid.eval_seed,
                          "video": grid.video and seed == grid.seeds[0],
                          "argv": list(argv or sys.argv), "threads": threads})
    return tasks


Log = Callable[[str], None]


def _describe(res: dict[str, Any], k: int, n: int) -> str:
    what = {"done": "finished before, skipped", "eval": "evaluated",
            "train": "trained and evaluated"}[res["status"]]
    reward = res.get("mean_env_reward")
    tail = f", eval return {reward:.2f}" if isinstance(reward, float) else ""
    vid = f"; video failed ({res['video_error']})" if res.get("video_error") else ""
    return f"[{k}/{n}] {res['cell']} seed {res['seed']}: {what} in {res['wall_s']:.1f} s{tail}{vid}"


def _run_local(tasks: list[dict[str, Any]], jobs: int, log: Log) -> list[str]:
    failures: list[str] = []
    if jobs <= 1:
        for k, t in enumerate(tasks, 1):
            try:
                log(_describe(run_cell(t), k, len(tasks)))
            except (KeyboardInterrupt, ExperimentError):
                raise
            except Exception as e:  # noqa: BLE001  (one broken cell must not stop the others)
                failures.append(f"{t['cell']} seed {t['seed']}: {type(e).__name__}: {e}")
                log(f"[{k}/{len(tasks)}] {failures[-1]}")
        return failures
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: torch and pygame state do not survive a fork reliably.
    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(run_cell, t): t for t in tasks}
        try:
            for k, fut in enumerate(as_completed(futures), 1):
                t = futures[fut]
                try:
                    log(_describe(fut.result(), k, len(tasks)))
                except ExperimentError:
                    raise
                except Exception as e:  # noqa: BLE001  (one broken cell must not stop the others)
                    failures.append(f"{t['cell']} seed {t['seed']}: {type(e).__name__}: {e}")
                    log(f"[{k}/{len(tasks)}] {failures[-1]}")
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return failures


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ExperimentError("--executor ray needs Ray: pip install 'ray[default]'") from None
    return ray


def _run_ray(tasks: list[dict[str, Any]], address: str | None, log: Log) -> list[str]:
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        opts = {"include_dashboard": False} if address is None else {}
        ray.init(address=address, log_to_driver=False, **opts)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        refs = {remote.remote(t): t for t in tasks}
        pending, failures, k = list(refs), [], 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            k += 1
            t = refs[ready[0]]
            try:
                log(_describe(ray.get(ready[0]), k, len(tasks)))
            except Exception as e:  # noqa: BLE001  (one broken cell must not stop the others)
                cause = getattr(e, "cause", None) or e
                failures.append(f"{t['cell']} seed {t['seed']}: {type(cause).__name__}: {cause}")
                log(f"[{k}/{len(tasks)}] {failures[-1]}")
        return failures
    finally:
        if started:
            ray.shutdown()


@dataclass
class GridResult:
    out: Path
    report: Path | None
    failures: list[str]
    tasks: int


def run_grid(grid: Grid, out: Path, jobs: int = 1, executor: str = "local",
             address: str | None = None, log: Log = print,
             argv: list[str] | None = None) -> GridResult:
    """Run every unfinished cell x seed, then write the report from all finished ones."""
    if executor not in EXECUTORS:
        raise ExperimentError(f"unknown --executor {executor!r}; choose one of {', '.join(EXECUTORS)}")
    if jobs < 1:
        raise ExperimentError(f"--jobs must be at least 1, got {jobs}")
    if executor == "ray":
        _import_ray()
    from offline_llmrl.report import build_report, require_matplotlib

    require_matplotlib()
    validate(grid)
    out = Path(out)
    # One torch thread per Ray task (each reserves one CPU); a share of the cores per local job.
    threads = 1 if executor == "ray" else (max(1, (os.cpu_count() or 1) // jobs) if jobs > 1 else None)
    tasks = plan(grid, out, argv, threads)
    todo = []
    for t in tasks:
        # run_status refuses stale results (another config in the same folder) before any work.
        status = run_status(Path(t["run"]), _cfg(t), t["episodes"], t["eval_seed"])
        if status != "done" or (t["video"] and find_video(Path(t["run"])) is None):
            todo.append(t)
    out.mkdir(parents=True, exist_ok=True)
    (out / "grid.yml").write_text(yaml.safe_dump(grid.to_dict(), sort_keys=False))
    skipped = len(tasks) - len(todo)
    if skipped:
        log(f"{skipped} of {len(tasks)} runs already finished in {out}; skipping them")
    if executor == "ray" and todo:
        failures = _run_ray(todo, address, log)
    else:
        failures = _run_local(todo, jobs, log)
    report = build_report(out, video=grid.video, log=log)
    return GridResult(out=out, report=report, failures=failures, tasks=len(tasks))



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
