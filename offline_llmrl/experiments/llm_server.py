"""One model server for a whole grid: llama-cpp-python's OpenAI-compatible server on loopback.

``experiment GRID --llm-server auto`` loads the llama cells' model once in one server, points
every llama cell at it (``--backend openai`` with its URL; the cells keep their prompts and the
decision cache is the one every run shares), and stops the server when the grid ends, fails or
is interrupted. ``--base-url URL`` points the cells at a server that is already running.
"""

from __future__ import annotations

import copy
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

from offline_llmrl.backends.llama import default_threads, resolve_model
from offline_llmrl.config import default_prompt, llm_options
from offline_llmrl.experiments.grid import ExperimentError, Grid

SERVER_LOG = "llm-server.log"
MODEL_NAME = "grid-model"  # the name the cells send; the server serves one model


def llama_cells(grid: Grid) -> list[Any]:
    """The cells whose per-step decisions come from llama; a proxy cell's judge is its own
    model (the judge adapter, in-process), not served."""
    return [c for c in grid.cells if c.config.get("llm", {}).get("backend") == "llama"
            and c.config.get("reward", {}).get("name") != "proxy"]


def server_model(grid: Grid) -> tuple[Path, Path | None, int | None]:
    """The one (model file, adapter, threads) of the grid's llama cells; they must agree."""
    cells = llama_cells(grid)
    if not cells:
        raise ExperimentError(f"--llm-server: grid {grid.name} has no llama cell to serve; "
                              "pass --backend llama, or leave --llm-server out")
    found = {}
    for c in cells:
        llm = c.config["llm"]
        opts = llm.get("options", {})
        prompt = llm.get("prompt") or default_prompt(None, "llama", opts.get("model"),
                                                     opts.get("adapter"))
        opts = llm_options("llama", prompt, opts)
        found[c.name] = (*resolve_model(opts.get("model"), opts.get("adapter")),
                         opts.get("n_threads"))
    first = next(iter(found.values()))
    other = next((n for n, v in found.items() if v[:2] != first[:2]), None)
    if other is not None:
        raise ExperimentError(f"--llm-server serves one model, but cell {other} runs "
                              f"{found[other][0].name} and another cell {first[0].name}; "
                              "split the grid, or give every llama cell the same --model")
    return first


def serve_cells(grid: Grid, base_url: str) -> Grid:
    """A copy whose llama cells ask the server at ``base_url`` (prompts as they would have)."""
    g = copy.deepcopy(grid)
    for c in llama_cells(g):
        llm = c.config["llm"]
        opts = llm.get("options", {})
        llm.setdefault("prompt", default_prompt(None, "llama", opts.get("model"),
                                                opts.get("adapter")))
        llm["backend"] = "openai"
        llm["options"] = {"base_url": base_url, "model": MODEL_NAME}
    return g


PORT_TRIES = 5  # starts of the server on a new port when the chosen one was taken meanwhile


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LlamaServer:
    """``python -m llama_cpp.server`` for one model on 127.0.0.1; a context manager."""

    def __init__(self, model: Path, adapter: Path | None, log_path: Path,
                 n_threads: int | None = None, n_ctx: int = 2048, timeout_s: float = 180.0) -> None:
        self.model, self.adapter, self.log_path = Path(model), adapter, Path(log_path)
        self.n_threads, self.n_ctx, self.timeout_s = n_threads, n_ctx, timeout_s
        self.proc: subprocess.Popen | None = None
        self.url = ""

    def start(self) -> str:
        try:
            import llama_cpp.server  # noqa: F401
        except ImportError:
            raise ExperimentError("--llm-server auto needs llama.cpp's server: "
                                  "pip install 'offline-llmrl[server]'") from None
        # the free port is chosen before the server binds it, so another process may take it
        # in between: a server that exits on a port in use is started again on a new port
        for _ in range(PORT_TRIES):
            url = self._launch(_free_port())
            if url is not None:
                return url
        raise ExperimentError(f"the llama.cpp server found its port taken {PORT_TRIES} times; "
                              f"see {self.log_path}")

    def _launch(self, port: int) -> str | None:
        """Start the server on ``port``; its URL once it answers, None when the port was taken."""
        self.url = f"http://127.0.0.1:{port}/v1"
        cmd = [sys.executable, "-m", "llama_cpp.server", "--model", str(self.model),
               "--model_alias", MODEL_NAME, "--host", "127.0.0.1", "--port", str(port),
               "--n_ctx", str(self.n_ctx)]
        if self.adapter is not None:
            cmd += ["--lora_path", str(self.adapter)]
        # the in-process backend's threads where none are given (OFFLINE_LLMRL_THREADS, else
        # up to 2), not llama.cpp's own default of every core
        cmd += ["--n_threads", str(self.n_threads or default_threads())]
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = self.log_path.open("ab")
        start = log.tell()
        self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
        log.close()
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                with self.log_path.open("rb") as f:
                    f.seek(start)
                    text = f.read().decode(errors="replace")
                if "address already in use" in text.lower():
                    return None
                tail = text.strip().splitlines()[-1:] or [""]
                raise ExperimentError(f"the llama.cpp server exited with {self.proc.returncode} "
                                      f"({tail[0][:160]}); see {self.log_path}")
            try:
                urllib.request.urlopen(f"{self.url}/models", timeout=1).close()
                return self.url
            except OSError:
                time.sleep(0.3)
        self.stop()
        raise ExperimentError(f"the llama.cpp server did not answer within {self.timeout_s:.0f} s; "
                              f"see {self.log_path}")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self) -> LlamaServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
