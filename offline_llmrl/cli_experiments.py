"""``experiment``, ``report`` and ``video``: the experiment commands of the ``offline-llmrl`` CLI."""

from __future__ import annotations

import sys
from pathlib import Path

import typer


def _cli_error(e: Exception):
    from offline_llmrl.cli import CliError

    return CliError(str(e).splitlines()[0])


def experiment(
    grid: str = typer.Argument(..., help="a named grid (rq1, rq2, rq3) or a grid .yml/.yaml file"),
    out: Path = typer.Option(None, help="experiment folder (default results/<grid>)"),
    jobs: int = typer.Option(1, help="cells run in parallel processes (local executor)"),
    executor: str = typer.Option("local", help="local | ray"),
    address: str = typer.Option(None, help="Ray cluster address (default: start a local Ray)"),
    backend: str = typer.Option(None, help="backend of the LLM cells: rules | llama | openai | ..."),
    timesteps: int = typer.Option(None, help="training steps of every cell"),
    seeds: str = typer.Option(None, help="seeds, e.g. 0,1,2 or 0-4"),
    episodes: int = typer.Option(None, help="evaluation episodes per run (grid default 5)"),
    hyperparams: Path = typer.Option(None, help="YAML of SB3 overrides; dqn:/ppo: keys per algo"),
    model: Path = typer.Option(None, help="GGUF file (llama) or model name (openai)"),
    threads: int = typer.Option(None, help="CPU threads for llama"),
    video: bool = typer.Option(None, "--video/--no-video",
                               help="one evaluation video per agent (default: the grid's `video:`)"),
):
    """Run a grid of cells x seeds (skipping finished runs) and write its report."""
    from offline_llmrl import experiments as X
    from offline_llmrl.cli import CliError, _backend_options, _read_config

    if executor not in X.EXECUTORS:
        raise CliError(f"unknown --executor {executor!r}; choose one of {', '.join(X.EXECUTORS)}")
    if jobs < 1:
        raise CliError(f"--jobs must be at least 1, got {jobs}")
    if backend == "none":
        raise CliError("--backend none leaves the LLM cells without an LLM; "
                       "choose one of rules, llama, openai, transformers")
    try:
        g = X.load_grid(grid)
        g = X.override(g, backend=backend, timesteps=timesteps,
                       seeds=X.parse_seeds(seeds) if seeds is not None else None,
                       episodes=episodes,
                       hyperparams=_read_config(hyperparams) if hyperparams else None,
                       backend_options=_backend_options(model, threads, None), video=video)
        result = X.run_grid(g, out or Path("results") / g.name, jobs=jobs, executor=executor,
                            address=address, log=typer.echo, argv=sys.argv)
    except X.ExperimentError as e:
        raise _cli_error(e) from None
    typer.echo(f"report: {result.report}")
    if result.failures:
        typer.echo(f"error: {len(result.failures)} of {result.tasks} runs failed; first: "
                   f"{result.failures[0]}; rerun the same command to retry them", err=True)
        raise typer.Exit(1)


def report(
    out: Path = typer.Argument(..., help="an experiment folder made by `experiment`"),
    video: bool = typer.Option(True, "--video/--no-video", help="render videos that are missing"),
):
    """Rebuild results.csv, results.md, figures and report.html from the finished cells."""
    from offline_llmrl.experiments import ExperimentError
    from offline_llmrl.report import build_report

    try:
        path = build_report(out, video=video, log=typer.echo)
    except ExperimentError as e:
        raise _cli_error(e) from None
    typer.echo(f"report: {path}")


def video(
    run: Path = typer.Argument(..., help="a run folder made by `train` or `experiment`"),
    episodes: int = typer.Option(1, help="evaluation episodes to record"),
    seed: int = typer.Option(100, help="seed of the first episode"),
    out: Path = typer.Option(Path("videos"), help="folder for the videos"),
    fmt: str = typer.Option("auto", "--format", help="auto (mp4 if ffmpeg, else gif) | mp4 | gif"),
):
    """Record evaluation episodes of a trained agent as videos (offscreen rendering)."""
    from offline_llmrl.cli import CliError
    from offline_llmrl.video import FORMATS, VideoError, record_run

    if fmt not in FORMATS:
        raise CliError(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if episodes <= 0:
        raise CliError(f"--episodes must be positive, got {episodes}")
    try:
        paths = record_run(run, out, episodes, seed, fmt)
    except VideoError as e:
        raise _cli_error(e) from None
    for p in paths:
        typer.echo(str(p))


def register(app: typer.Typer) -> None:
    """Add ``experiment``, ``report`` and ``video`` to the CLI."""
    app.command()(experiment)
    app.command()(report)
    app.command()(video)
