"""Where the shipped data files (prompts, grammars, configs) live, in a wheel or a checkout."""

from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """``prompts``, ``grammars``, ``configs`` or ``models``: inside the wheel, else the checkout."""
    for base in (_PKG / "_data", _PKG.parent):
        if (base / name).is_dir():
            return base / name
    raise FileNotFoundError(f"data folder {name!r} is missing from the installation")


def models_dir() -> Path:
    """Writable folder for model weights: $OFFLINE_LLMRL_MODELS, else ./models of a checkout."""
    env = os.environ.get("OFFLINE_LLMRL_MODELS")
    if env:
        return Path(env)
    checkout = _PKG.parent / "models"
    if (checkout / "README.md").exists() and os.access(checkout, os.W_OK):
        return checkout
    return Path.home() / ".cache" / "offline-llmrl" / "models"


def cache_path() -> Path:
    env = os.environ.get("OFFLINE_LLMRL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "offline-llmrl" / "decisions.sqlite"
