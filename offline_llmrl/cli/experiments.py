"""``experiment``, ``report``, ``release`` and ``video``: grids of runs, their report, their
agents for release, and agent videos."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from offline_llmrl.cli.app import app
from offline_llmrl.cli.options import (
    CliError,
    backend_options,
    positive,
    read_yaml,
    shipped_grids,
)


@app.command()
def experiment(
    grid: str = typer.Argument(..., help="a grid shipped in experiments/ ("
                               f"{', '.join(shipped_grids())}) or a grid .yml/.yaml file"),
    out: Path = typer.Option(None, help="experiment folder (default results/<grid>)"),
    jobs: int = typer.Option(1, help="cells run in parallel processes (local executor)"),
    executor: str = typer.Option("local", help="local | ray"),
    address: str = typer.Option(None, help="Ray cluster address (default: start a local Ray)"),
    backend: str = typer.Option(None, help="backend of the LLM cells: rules | llama | openai | ..."),
    timesteps: int = typer.Option(None, help="training steps of every cell"),
    sim: str = typer.Option(None, "--sim", help="what trains every cell: highway-env | envpool "
                            "(default: each cell's sim:, else EnvPool for the straight highway "
                            "where installed); evaluation stays on each cell's eval_sim "
                            "(highway-env unless set)"),
    seeds: str = typer.Option(None, help="seeds, e.g. 0,1,2 or 0-4"),
    episodes: int = typer.Option(None, help="evaluation episodes per run (default: the grid's "
                                 "`episodes:`, 50 where it sets none)"),
    hyperparams: Path = typer.Option(None, help="YAML of SB3 overrides; dqn:/ppo: keys per algo"),
    model: Path = typer.Option(None, help="GGUF file (llama) or model name (openai)"),
    threads: int = typer.Option(None, help="CPU threads for llama"),
    video: bool = typer.Option(None, "--video/--no-video",
                               help="one evaluation video per agent (default: the grid's `video:`)"),
    cells: str = typer.Option(None, help="run only these cells (comma-separated names or "
                                         "patterns, e.g. 'combined-*'); the report covers all"),
    llm_server: str = typer.Option("none", "--llm-server",
                                   help="auto: one llama.cpp server on loopback loads the llama "
                                   "cells' model once and answers them all (pip install "
                                   "'.[server]'); none: each cell loads its own"),
    base_url: str = typer.Option(None, help="the llama cells ask this OpenAI-compatible server "
                                            "instead (one already running)"),
):
    """Run a grid of cells x seeds (skipping finished runs) and write its report."""
    from offline_llmrl.experiments.grid import load_grid, override, parse_seeds
    from offline_llmrl.experiments.runner import EXECUTORS, run_grid

    if executor not in EXECUTORS:
        raise CliError(f"unknown --executor {executor!r}; choose one of {', '.join(EXECUTORS)}")
    if jobs < 1:
        raise CliError(f"--jobs must be at least 1, got {jobs}")
    if backend == "none":
        raise CliError("--backend none leaves the LLM cells without an LLM; "
                       "choose one of rules, llama, openai, transformers")
    g = load_grid(grid)
    g = override(g, backend=backend, timesteps=timesteps,
                 seeds=parse_seeds(seeds) if seeds is not None else None,
                 episodes=episodes,
                 hyperparams=read_yaml(hyperparams, "SB3 settings") if hyperparams else None,
                 backend_options=backend_options(model, threads), video=video, sim=sim)
    only = [c.strip() for c in cells.split(",") if c.strip()] if cells is not None else None
    if llm_server not in ("auto", "none"):
        raise CliError(f"unknown --llm-server {llm_server!r}; choose auto or none")
    if llm_server == "auto" and base_url:
        raise CliError("--llm-server auto starts its own server; leave out --base-url (or use "
                       "--base-url alone for a server that is already running)")
    out_dir = out or Path("results") / g.name
    if base_url or llm_server == "auto":
        from offline_llmrl.experiments.grid import validate
        from offline_llmrl.experiments.llm_server import (
            SERVER_LOG,
            LlamaServer,
            serve_cells,
            server_model,
        )

        model_file, adapter, n_threads = server_model(g)
        validate(serve_cells(g, base_url or "http://127.0.0.1:1/v1"))  # before anything starts
        if base_url:
            g = serve_cells(g, base_url)
        else:
            server = LlamaServer(model_file, adapter, out_dir / SERVER_LOG, n_threads)
            typer.echo(f"starting one llama.cpp server for {model_file.name} "
                       f"(log: {out_dir / SERVER_LOG})")
            with server:
                typer.echo(f"llama cells ask {server.url}")
                result = run_grid(serve_cells(g, server.url), out_dir, jobs=jobs,
                                  executor=executor, address=address, log=typer.echo,
                                  argv=sys.argv, cells=only)
            _finish(result)
            return
    result = run_grid(g, out_dir, jobs=jobs, executor=executor,
                      address=address, log=typer.echo, argv=sys.argv, cells=only)
    _finish(result)


def _finish(result) -> None:  # noqa: ANN001
    typer.echo(f"report: {result.report}")
    if result.failures:
        typer.echo(f"error: {len(result.failures)} of {result.tasks} runs failed; first: "
                   f"{result.failures[0]}; rerun the same command to retry them", err=True)
        raise typer.Exit(1)


@app.command()
def report(
    out: Path = typer.Argument(..., help="an experiment folder made by `experiment`"),
    video: bool = typer.Option(True, "--video/--no-video", help="render videos that are missing"),
):
    """Rebuild results.csv, results.md, figures and report.html from the finished cells."""
    from offline_llmrl.experiments.report import build_report

    typer.echo(f"report: {build_report(out, video=video, log=typer.echo)}")


@app.command()
def release(
    out: Path = typer.Argument(..., help="an experiment folder made by `experiment`"),
    dest: Path = typer.Argument(..., help="release folder, e.g. results/reported/<grid>"),
    max_mb: float = typer.Option(30.0, "--max-mb", help="refuse a release of run files heavier "
                                 "than this (0: no limit)"),
    dry_run: bool = typer.Option(False, "--dry-run", help="only measure what would be copied"),
    policy_only: bool = typer.Option(False, "--policy-only", help="each model.zip without its "
                                     "optimizer's state: the same policy and evaluation, about "
                                     "half the size; a run continued from it restarts Adam"),
):
    """Copy each finished run's config.yml, summary.json, eval.json and episodes.csv (gzipped),
    and model.zip for the 3 lowest seeds of each cell (no replay buffer, checkpoints or logs),
    and the grid to DEST, and build its report there."""
    from offline_llmrl.experiments.release import folder_bytes, mb
    from offline_llmrl.experiments.release import release as run_release

    rel = run_release(out, dest, max_mb=max_mb, dry_run=dry_run, log=typer.echo,
                      policy_only=policy_only)
    if dry_run:
        typer.echo(f"would release {rel.runs} runs to {dest}: {mb(rel.bytes)} of run files")
    else:
        typer.echo(f"released {rel.runs} runs to {dest}: {mb(folder_bytes(dest))} in all")


@app.command()
def video(
    run: Path = typer.Argument(..., help="a run folder made by `train` or `experiment`"),
    episodes: int = typer.Option(1, help="evaluation episodes to record"),
    seed: int = typer.Option(None, help="seed of the first episode (default: 10000, the first "
                             "evaluation episode)"),
    out: Path = typer.Option(Path("videos"), help="folder for the videos"),
    fmt: str = typer.Option("auto", "--format", help="auto (mp4 if ffmpeg, else gif) | mp4 | gif"),
):
    """Record evaluation episodes of a trained agent as videos (offscreen rendering)."""
    from offline_llmrl.evaluation import EVAL_SEED
    from offline_llmrl.video import FORMATS, record_run

    seed = EVAL_SEED if seed is None else seed
    if fmt not in FORMATS:
        raise CliError(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")
    positive(episodes, "--episodes")
    for p in record_run(run, out, episodes, seed, fmt):
        typer.echo(str(p))
