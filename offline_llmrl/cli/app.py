"""The ``offline-llmrl`` Typer app that every command module adds its commands to."""

from __future__ import annotations

import typer

from offline_llmrl.cli.options import renamed_option

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  context_settings={"token_normalize_func": renamed_option},
                  help="RL driving agents with rewards shaped by a local language model.")
models_app = typer.Typer(no_args_is_help=True, help="The bundled model: fetch, list, merge an adapter.")
app.add_typer(models_app, name="models")
