"""``offline-llmrl judge``: the proxy judge's verdicts on a trained run's episodes."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add the ``judge`` command to ``app``."""

    @app.command()
    def judge(
        run: Path = typer.Argument(..., help="a run folder made by `train`"),
        episodes: int = typer.Option(5, help="episodes to roll out and judge"),
        seed: int = typer.Option(100, help="seed of the first episode"),
        backend: str = typer.Option(None, help="rules | llama | openai (default: the run's)"),
        objective: str = typer.Option(None, help="prompts/proxy/<objective> or a folder "
                                                 "(default: the run's)"),
        model: Path = typer.Option(None, help="GGUF file (llama) or model name (openai)"),
        base_url: str = typer.Option(None, help="OpenAI-compatible server URL"),
        threads: int = typer.Option(None, help="CPU threads for llama"),
        n_ctx: int = typer.Option(None, help="context size for llama"),
        as_json: bool = typer.Option(False, "--json", help="one JSON object with every verdict"),
    ) -> None:
        """The judge's Yes/No on episodes of a trained agent, with the episode text it read."""
        from offline_llmrl.cli import CliError
        from offline_llmrl.proxy import JUDGES, judge_run, yes_rate

        if episodes <= 0:
            raise CliError(f"--episodes must be positive, got {episodes}")
        if backend is not None and backend not in JUDGES:
            raise CliError(f"unknown judge --backend {backend!r}; choose one of {', '.join(JUDGES)}")
        opts: dict[str, object] = {}
        if model is not None:
            opts["model"] = str(model)
        if base_url is not None:
            opts["base_url"] = base_url
        if threads:
            opts["n_threads"] = threads
        if n_ctx:
            opts["n_ctx"] = n_ctx
        verdicts = judge_run(run, episodes, seed, backend=backend, objective=objective,
                             backend_options=opts)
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
