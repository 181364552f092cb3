"""What the commands share: the error of bad input, options, and reading their values."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
import yaml

from offline_llmrl.backends.base import ON_ERROR
from offline_llmrl.backends.transformers_hf import DEVICES
from offline_llmrl.errors import OfflineLLMRLError
from offline_llmrl.paths import data_dir
from offline_llmrl.scene import Scene


class CliError(OfflineLLMRLError):
    """Bad input on the command line."""


# options renamed, still read under the old name (with a one-line notice on stderr) until the
# next release: --config held the highway-env overrides, beside the run's own config.yml. Click
# normalises every option name, declared or given, through ``renamed_option``: no command may
# declare an old name here.
RENAMED_OPTIONS = {"config": "env-config"}


def renamed_option(token: str) -> str:
    """Click's ``token_normalize_func`` for the app (an option's name without its dashes): an
    old name is read as the new one, with a one-line notice on stderr."""
    new = RENAMED_OPTIONS.get(token)
    if new is None:
        return token
    typer.echo(f"note: --{token} is now --{new}; --{token} is read as --{new} until the next "
               "release", err=True)
    return new


def read_yaml(path: Path | None, what: str = "highway-env config keys") -> dict[str, Any]:
    """A YAML mapping file (``--env-config``, ``--hyperparams``); ``{}`` where none is given."""
    if path is None:
        return {}
    if not path.exists():
        raise CliError(f"config file {path} not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f":{mark.line + 1}" if mark else ""
        raise CliError(f"{path}{line}: not valid YAML ({getattr(e, 'problem', e)})") from None
    if not isinstance(data, dict):
        raise CliError(f"{path}:1: expected a mapping of {what}")
    return data


def shipped_grids() -> list[str]:
    """The grids shipped in ``experiments/``, by name (``experiment --help`` lists them; read
    without importing the grid schema, which imports torch)."""
    try:
        root = data_dir("experiments")
    except FileNotFoundError:
        return []
    return sorted(p.stem for p in root.iterdir() if p.suffix in (".yml", ".yaml"))


def scene_at(env_id: str, seed: int, steps: int, config: dict[str, Any]) -> Scene:
    """The scene after ``steps`` IDLE steps from a seeded reset."""
    from offline_llmrl.actions import env_action_index
    from offline_llmrl.env import make_raw_env

    non_negative(steps, "--steps")
    non_negative(seed, "--seed")
    env = make_raw_env(env_id, config)
    env.reset(seed=seed)
    for _ in range(steps):
        env.step(env_action_index(env)["IDLE"])
    scene = Scene.from_env(env)
    env.close()
    return scene


def backend_options(model: Path | str | None = None, threads: int | None = None,
                    n_ctx: int | None = None, adapter: str | None = None,
                    base_url: str | None = None, on_error: str | None = None,
                    n_batch: int | None = None, reasoning_tokens: int | None = None, *,
                    gpu_layers: int | None = None, device: str | None = None
                    ) -> dict[str, Any]:
    """The backend options given on the command line; the backend checks that it takes them."""
    if reasoning_tokens is not None and reasoning_tokens < 0:
        raise CliError(f"--reasoning-tokens must be >= 0, got {reasoning_tokens}")
    if gpu_layers is not None and gpu_layers < -1:
        raise CliError(f"--gpu-layers is a number of layers >= 0, or -1 for all; got {gpu_layers}")
    if device is not None and device not in DEVICES:
        raise CliError(f"unknown --device {device!r}; choose one of {', '.join(DEVICES)}")
    if on_error is not None and on_error not in ON_ERROR:
        raise CliError(f"unknown --on-llm-error {on_error!r}; choose one of {', '.join(ON_ERROR)}")
    given = {"model": str(model) if model is not None else None, "n_threads": threads or None,
             "n_ctx": n_ctx or None, "adapter": adapter, "base_url": base_url,
             "on_error": on_error, "n_batch": n_batch or None,
             "reasoning_tokens": reasoning_tokens or None, "n_gpu_layers": gpu_layers,
             "device": device}
    return {k: v for k, v in given.items() if v is not None}


def check_mode(mode: str) -> str:
    if mode not in ("one", "two"):
        raise CliError(f"unknown --mode {mode!r}; choose one of one, two")
    return mode


def positive(value: int | None, flag: str) -> int | None:
    if value is not None and value <= 0:
        raise CliError(f"{flag} must be positive, got {value}")
    return value


def non_negative(value: int | None, flag: str) -> int | None:
    if value is not None and value < 0:
        raise CliError(f"{flag} must be >= 0, got {value}")
    return value


EnvOpt = typer.Option("highway-fast-v0", "--env", help="highway-env id")
ConfigOpt = typer.Option(None, "--env-config", help="YAML of highway-env config overrides (the "
                         "env's settings; --config before, read until the next release)")
ModelOpt = typer.Option(None, help="GGUF file (llama), checkpoint (transformers) or model name (openai)")
AdapterOpt = typer.Option(None, help="LoRA adapter GGUF for llama (a path, or the file name of one in "
                                        "models/adapters/), or 'none'")
BaseUrlOpt = typer.Option(None, help="OpenAI-compatible server URL")
ThreadsOpt = typer.Option(None, help="CPU threads for llama")
NCtxOpt = typer.Option(None, help="context size for llama")
NBatchOpt = typer.Option(None, "--n-batch", help="llama: prompt tokens evaluated per batch")
ReasonOpt = typer.Option(None, "--reasoning-tokens",
                         help="llama: free reasoning of at most N tokens before the answer (0: off)")
GpuLayersOpt = typer.Option(None, "--gpu-layers",
                            help="llama: layers on the GPU (-1: all; 0, the default: none); needs "
                            "a CUDA build (OFFLINE_LLMRL_CUDA=1 bash scripts/setup.sh), a CPU "
                            "build ignores it")
DeviceOpt = typer.Option(None, "--device", help="transformers: cpu (default) | cuda | auto")
OnErrorOpt = typer.Option(None, help="openai: fallback | zero | fail after retries")
SceneOpt = typer.Option(None, "--scene", help="scene text: paper | compact (default: the variant's)")
PromptOpt = typer.Option(None, help="prompt variant name or folder (default: `paper`, the paper's; "
                         "`adapter-lookahead-conservative` for the bundled model with its adapter)")
NoCacheOpt = typer.Option(False, "--no-cache", help="bypass the decision cache")
JsonOpt = typer.Option(False, "--json", help="one JSON object")
