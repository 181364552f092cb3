"""``judge``: the proxy judge's verdicts on a trained run's episodes."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from offline_llmrl.cli.app import app
from offline_llmrl.cli.options import (
    BaseUrlOpt,
    CliError,
    DeviceOpt,
    GpuLayersOpt,
    ModelOpt,
    NCtxOpt,
    ThreadsOpt,
    backend_options,
    non_negative,
    positive,
)


@app.command()
def judge(
    run: Path = typer.Argument(..., help="a run folder made by `train`"),
    episodes: int = typer.Option(5, help="episodes to roll out and judge"),
    seed: int = typer.Option(100, help="seed of the first episode"),
    backend: str = typer.Option(None, help="rules | llama | openai | transformers "
                                "(default: the run's)"),
    objective: str = typer.Option(None, help="prompts/proxy/<objective> or a folder "
                                             "(default: the run's)"),
    model: Path = ModelOpt,
    base_url: str = BaseUrlOpt,
    threads: int = ThreadsOpt,
    n_ctx: int = NCtxOpt,
    gpu_layers: int = GpuLayersOpt,
    device: str = DeviceOpt,
    as_json: bool = typer.Option(False, "--json", help="one JSON object with every verdict"),
) -> None:
    """The judge's Yes/No on episodes of a trained agent, with the episode text it read."""
    from offline_llmrl.evaluation import judge_run, yes_rate
    from offline_llmrl.rewards.judges import JUDGES

    positive(episodes, "--episodes")
    non_negative(seed, "--seed")
    if backend is not None and backend not in JUDGES:
        raise CliError(f"unknown judge --backend {backend!r}; choose one of {', '.join(JUDGES)}")
    verdicts = judge_run(run, episodes, seed, backend=backend, objective=objective,
                         backend_options=backend_options(model, threads, n_ctx, base_url=base_url,
                                                         gpu_layers=gpu_layers, device=device))
    rate = yes_rate(verdicts)
    if as_json:
        typer.echo(json.dumps({"run": str(run), "yes_rate": rate, "verdicts": verdicts}))
        return
    for v in verdicts:
        typer.echo(f"episode {v['episode']} (seed {v['seed']}): {v['verdict']}"
                   f"{'' if v['valid'] else ' (no valid answer from the judge)'}"
                   f"  [{v['judge']}]  {v['raw'] if v['raw'] not in ('Yes', 'No') else ''}"
                   .rstrip())
        typer.echo("  " + v["text"].replace("\n", "\n  ") + "\n")
    yes = sum(v["reward"] for v in verdicts)
    typer.echo(f"yes {yes:.0f}/{len(verdicts)} ({rate:.0%})")
