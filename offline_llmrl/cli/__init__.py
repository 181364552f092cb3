"""The ``offline-llmrl`` command line: parses, builds configs, calls the modules below it.

``app.py`` holds the Typer app; each command module adds its commands to it; ``options.py``
holds what they share. ``main`` prints any ``OfflineLLMRLError`` as one line and exits 2 (bad
input); 130 is an interrupted run (its model saved), 143 the same after SIGTERM, 1 a run
that failed.
"""

from __future__ import annotations

import signal
import sys
import threading

import typer

from offline_llmrl.cli.app import app
from offline_llmrl.errors import OfflineLLMRLError, Terminated

# each module adds its commands; this order is the order of `--help`
from offline_llmrl.cli import runs, models, experiments, compare, judge, finetune  # noqa: F401, E402  # isort: skip


_signalled: list[int] = []  # SIGTERM seen: Typer turns the interrupt into exit 130, main makes it 143


def _terminate(signum: int, frame: object) -> None:
    _signalled.append(signum)
    raise Terminated


def main() -> None:
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main_thread else None
    try:
        _main()
    finally:
        if in_main_thread:  # called in-process (tests, notebooks): leave SIGTERM as it was
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
            _signalled.clear()


def _main() -> None:
    try:
        app()
    except OfflineLLMRLError as e:
        typer.echo(f"error: {str(e).splitlines()[0]}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(143 if _signalled else 130)
    except SystemExit as e:
        if _signalled and e.code == 130:
            sys.exit(143)
        raise
