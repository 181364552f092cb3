"""mkdocs hook: the CLI reference page, generated from the Typer app at build time.

A page holding the line ``<!-- cli-reference -->`` gets, in its place, what
``typer offline_llmrl.cli utils docs --name offline-llmrl`` prints: every command, argument and
option with its help and default, from the code that parses them.
"""

from __future__ import annotations

import re

MARKER = "<!-- cli-reference -->"


def cli_markdown() -> str:
    import click
    import typer
    from typer.cli import get_docs_for_click

    from offline_llmrl.cli import app

    command = typer.main.get_command(app)
    ctx = click.Context(command, info_name="offline-llmrl")
    text = get_docs_for_click(obj=command, ctx=ctx, name="offline-llmrl")
    # the page has its own title: the app's headings go one level down
    return re.sub(r"^(#+) ", r"#\1 ", text, flags=re.M).strip() + "\n"


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ANN001
    if MARKER in markdown:
        return markdown.replace(MARKER, cli_markdown())
    return markdown
