"""Running a grid: one task per cell and seed, resumable, on local processes or on Ray, then the report.

A rerun skips the finished runs, evaluates again the trained ones and trains the rest from scratch.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import socket
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from offline_llmrl.config import TrainConfig
from offline_llmrl.evaluation import evaluate_run, judged_episodes
from offline_llmrl.experiments.grid import (
    ExperimentError,
    Grid,
    find_video,
    match_cells,
    run_dir,
    train_config,
    validate,
)
from offline_llmrl.experiments.report import build_report, render_cell_video, require_matplotlib
from offline_llmrl.prompts import RENAMED
from offline_llmrl.runs import RunFolder
from offline_llmrl.training import train


def _leaves(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"llm": {"backend": x}}`` as ``{"llm.backend": x}``, so a mismatch names its setting."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if k in ("reward", "llm") and isinstance(v, dict) and not prefix:
            out.update(_leaves(v, f"{k}."))
        else:
            out[prefix + k] = v
    return out


def _no_url(options: Any) -> Any:
    return {k: v for k, v in options.items() if k != "base_url"} if isinstance(options, dict) \
        else options


def run_status(run: Path, cfg: TrainConfig, episodes: int, eval_seed: int,
               judges: dict[str, Any] | None = None) -> str:
    """``done`` (skip), ``eval`` (trained, evaluate again: another number of episodes, another
    first seed, no per-episode records or missing verdicts) or ``train`` (from scratch)."""
    folder = RunFolder(Path(run))
    if folder.is_run():
        saved = _leaves(folder.load_config().to_dict())
        want = _leaves(cfg.to_dict())
        # where the server listens is not what was run (--llm-server auto picks a free port);
        # whether the replay buffer was kept does not change what was trained, nor where a
        # reward student would start in a run that has none
        moot = {"progress_bar", "llm.options", "save_replay_buffer"}
        if not cfg.llm.amortized(cfg.reward.spec):
            # a run with no reward student: where one would start, what would stand in for it
            # and how it would wait change nothing
            moot |= {"llm.student", "llm.stand_in", "llm.pace", "llm.warmup_labels",
                     "llm.parallel"}
        diff = [k for k in want if k not in moot and saved.get(k) != want[k]]
        if not diff and _no_url(saved.get("llm.options")) != _no_url(want.get("llm.options")):
            diff = ["llm.options"]
        if diff:
            k = diff[0]
            raise ExperimentError(f"{folder.path} was run with {k}={saved.get(k)!r}, the grid "
                                  f"asks for {want[k]!r}; pick a new --out or delete that folder")
    summary = folder.summary()
    trained = (summary is not None and not summary.get("interrupted")
               and int(summary.get("timesteps", 0)) >= cfg.timesteps)
    # a released run keeps its eval.json and summary.json, its model.zip only for a few seeds
    if folder.is_evaluated() and (folder.model_file.is_file() or trained):
        ev = folder.evaluation() or {}
        judged = judges is None or (ev.get("judge_objective") == judges["objective"] and all(
            f"yes_rate_{j}" in ev for j in judges["by"]))
        if ev.get("episodes") == episodes and ev.get("eval_seed", eval_seed) == eval_seed \
                and "per_episode" in ev and judged:
            return "done"
        if folder.model_file.is_file():
            return "eval"
    if folder.model_file.is_file() and trained:
        return "eval"
    return "train"


def _cfg(task: dict[str, Any]) -> TrainConfig:
    return TrainConfig.from_dict(task["config"])


def run_cell(task: dict[str, Any]) -> dict[str, Any]:
    """Train (unless trained), evaluate and, for a cell's first seed, record a video.

    Top level and plain-dict in, plain-dict out, so process pools and Ray can ship it.
    """
    if task.get("threads"):
        import torch

        torch.set_num_threads(int(task["threads"]))
    t0 = time.perf_counter()
    run = Path(task["run"])
    cfg = _cfg(task)
    status = run_status(run, cfg, task["episodes"], task["eval_seed"], task.get("judges"))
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
        folder = RunFolder(run)
        folder.eval_file.unlink(missing_ok=True)
        ev = evaluate_run(run, task["episodes"], task["eval_seed"])
        ev.update(eval_seed=task["eval_seed"], cell=task["cell"], seed=task["seed"],
                  sim=cfg.sim, eval_sim=cfg.eval_sim)
        if task.get("judges"):  # the grid's judges on the same evaluation episodes
            j = task["judges"]
            ev.update(judged_episodes(folder.policy(cfg), cfg.env_id, cfg.env_config,
                                      task["episodes"], task["eval_seed"], j["objective"], j["by"]))
        tmp = folder.eval_file.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(ev, indent=2))
        # The rename is the finish mark: a killed evaluation leaves no eval.json behind.
        tmp.replace(folder.eval_file)
    ev = RunFolder(run).evaluation() or {}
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
            if seed not in c.seeds(grid.seeds):
                continue
            cfg = train_config(c, seed)
            tasks.append({"grid": grid.name, "cell": c.name, "label": c.label, "seed": seed,
                          "run": str(run_dir(out, c.name, seed)), "config": cfg.to_dict(),
                          "episodes": grid.episodes, "eval_seed": grid.eval_seed,
                          "video": grid.video and seed == grid.seeds[0],
                          "judges": grid.judges,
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


def _run_local(tasks: list[dict[str, Any]], jobs: int, address: str | None, log: Log) -> list[str]:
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
            # Ctrl-C, SIGTERM or a grid error: no worker outlives the grid (a killed run's
            # folder is retrained from scratch by the next call)
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return failures


def pack_folder(folder: Path) -> bytes | None:
    """A run folder as gzipped tar bytes (None if it does not exist), to travel with a task."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        tar.add(folder, arcname=".")
    return buf.getvalue()


def unpack_folder(data: bytes, folder: Path) -> None:
    """Replace ``folder`` by the packed one, atomically from the reader's side (unpacked beside
    it, then renamed into place)."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(tmp, filter="data")
    if folder.exists():
        shutil.rmtree(folder)
    tmp.rename(folder)


def run_cell_shipped(task: dict[str, Any]) -> tuple[dict[str, Any], bytes | None]:
    """``run_cell`` on a machine that may not see the driver's disk: the run folder travels in
    ``task["packed"]`` (what the driver has of it), is run in a local temporary folder and comes
    back packed with the result."""
    with tempfile.TemporaryDirectory(prefix="offline-llmrl-cell-") as tmp:
        local = Path(tmp) / Path(task["run"]).name
        if task.get("packed"):
            unpack_folder(task["packed"], local)
        result = run_cell({**{k: v for k, v in task.items() if k != "packed"}, "run": str(local)})
        result["run"] = task["run"]
        result["node"] = socket.gethostname() + f":{os.getpid()}"
        return result, pack_folder(local)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ExperimentError("--executor ray needs Ray: pip install 'ray[default]'") from None
    return ray


def _run_ray(tasks: list[dict[str, Any]], jobs: int, address: str | None, log: Log) -> list[str]:
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        opts = {"include_dashboard": False} if address is None else {}
        ray.init(address=address, log_to_driver=False, **opts)
        started = True
    try:
        # no shared filesystem is assumed: each run folder travels to its task and back
        remote = ray.remote(num_cpus=1, max_retries=0)(run_cell_shipped)
        refs = {remote.remote({**t, "packed": pack_folder(Path(t["run"]))}): t for t in tasks}
        pending, failures, k = list(refs), [], 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            k += 1
            t = refs[ready[0]]
            try:
                result, packed = ray.get(ready[0])
                if packed is not None:
                    unpack_folder(packed, Path(t["run"]))
                log(_describe(result, k, len(tasks)))
            except Exception as e:  # noqa: BLE001  (one broken cell must not stop the others)
                cause = getattr(e, "cause", None) or e
                failures.append(f"{t['cell']} seed {t['seed']}: {type(cause).__name__}: {cause}")
                log(f"[{k}/{len(tasks)}] {failures[-1]}")
        return failures
    finally:
        if started:
            ray.shutdown()


# (tasks, jobs, address, log) -> one line per failed task; jobs is for local, address for Ray.
Executor = Callable[[list[dict[str, Any]], int, str | None, Log], list[str]]
EXECUTORS: dict[str, Executor] = {"local": _run_local, "ray": _run_ray}


@dataclass
class GridResult:
    out: Path
    report: Path | None
    failures: list[str]
    tasks: int


def recorded_grid(grid: Grid, out: Path) -> dict[str, Any]:
    """What ``out/grid.yml`` records for a run of ``grid``: the grid, with the seeds an earlier
    run of the same grid in that folder recorded kept beside its own, so a grid run in chunks
    (``--seeds 0-4``, then ``--seeds 5-9``) is reported and released whole. Where anything but
    what its runs are made with differs (another grid, timesteps, episodes, a cell's settings),
    the new grid alone; what only the report reads (titles, labels, references, tables,
    figures) may change between the chunks."""
    new = grid.to_dict()
    path = Path(out) / "grid.yml"
    try:
        old = yaml.safe_load(path.read_text()) if path.is_file() else None
    except yaml.YAMLError:
        old = None
    if not isinstance(old, dict) or not isinstance(old.get("seeds"), list):
        return new
    if _what_runs(old) == _what_runs(new):
        new["seeds"] = sorted(set(old["seeds"]) | set(new["seeds"]))
    return new


_REPORT_ONLY = {"seeds", "title", "description", "reference", "tables", "figures", "source"}


def _what_runs(recorded: dict[str, Any]) -> dict[str, Any]:
    """A recorded grid less what only its report reads: what its runs were made with. A prompt
    recorded under a renamed variant's old name is the same prompt (``prompts.RENAMED``)."""
    out = {k: v for k, v in recorded.items() if k not in _REPORT_ONLY}
    out["cells"] = [_current_prompt({k: v for k, v in c.items() if k not in ("label", "reference")})
                    for c in recorded.get("cells") or [] if isinstance(c, dict)]
    return out


def _current_prompt(cell: dict[str, Any]) -> dict[str, Any]:
    llm = (cell.get("config") or {}).get("llm") if isinstance(cell.get("config"), dict) else None
    if not isinstance(llm, dict) or llm.get("prompt") not in RENAMED:
        return cell
    return {**cell, "config": {**cell["config"], "llm": {**llm, "prompt": RENAMED[llm["prompt"]]}}}


def run_grid(grid: Grid, out: Path, jobs: int = 1, executor: str = "local",
             address: str | None = None, log: Log = print,
             argv: list[str] | None = None, cells: list[str] | None = None) -> GridResult:
    """Run every unfinished cell x seed, then write the report from all finished ones.

    ``cells``: names or shell patterns; only those cells run (the report still covers all).
    """
    if executor not in EXECUTORS:
        raise ExperimentError(f"unknown --executor {executor!r}; choose one of {', '.join(EXECUTORS)}")
    if jobs < 1:
        raise ExperimentError(f"--jobs must be at least 1, got {jobs}")
    if executor == "ray":
        _import_ray()
    require_matplotlib()
    chosen = None if cells is None else {c.name for c in match_cells(grid.cells, cells)}
    if chosen is not None and not chosen:
        raise ExperimentError(f"--cells {','.join(cells)} matches no cell of {grid.name}; "
                              f"cells: {', '.join(c.name for c in grid.cells)}")
    # every cell's settings, before the first run: a bad one refuses the whole grid in one line
    validate(grid)
    out = Path(out)
    # One torch thread per Ray task (each reserves one CPU); a share of the cores per local job.
    threads = 1 if executor == "ray" else (max(1, (os.cpu_count() or 1) // jobs) if jobs > 1 else None)
    tasks = plan(grid, out, argv, threads)
    if chosen is not None:
        tasks = [t for t in tasks if t["cell"] in chosen]
    todo = []
    for t in tasks:
        # run_status refuses stale results (another config in the same folder) before any work.
        status = run_status(Path(t["run"]), _cfg(t), t["episodes"], t["eval_seed"],
                            t.get("judges"))
        if status != "done" or (t["video"] and find_video(Path(t["run"])) is None):
            todo.append(t)
    out.mkdir(parents=True, exist_ok=True)
    (out / "grid.yml").write_text(yaml.safe_dump(recorded_grid(grid, out), sort_keys=False))
    skipped = len(tasks) - len(todo)
    if skipped:
        log(f"{skipped} of {len(tasks)} runs already finished in {out}; skipping them")
    failures = EXECUTORS[executor](todo, jobs, address, log) if todo else []
    report = build_report(out, video=grid.video, log=log)
    return GridResult(out=out, report=report, failures=failures, tasks=len(tasks))
