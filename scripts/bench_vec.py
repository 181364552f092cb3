"""Vectorized envs against a slow server: DQN with --n-envs 1 and N on the same loopback server.

    python scripts/bench_vec.py --delay-ms 200 --n-envs 8 --steps 400 --json

The server is an OpenAI-compatible chat endpoint on 127.0.0.1 that waits ``--delay-ms`` before
each answer (standing in for a remote GPU) and answers a valid decision; it serves requests in
parallel, as vLLM or llama.cpp's server with several slots would. Every step asks it (budget
1.0, decision cache off), so the figure is env steps per second of training with the LLM on the
critical path, side by side in one process.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl.config import TrainConfig  # noqa: E402
from offline_llmrl.training import train  # noqa: E402


class SlowServer:
    """Chat completions after a fixed delay; counts requests and the most in flight at once."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s, self.requests, self.in_flight, self.peak = delay_s, 0, 0, 0
        lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # noqa: ANN002, ANN201
                pass

            def do_POST(self):  # noqa: ANN201, N802
                n = int(self.headers.get("Content-Length", 0))
                self.rfile.read(n)
                with lock:
                    outer.requests += 1
                    outer.in_flight += 1
                    outer.peak = max(outer.peak, outer.in_flight)
                time.sleep(outer.delay_s)
                with lock:
                    outer.in_flight -= 1
                body = json.dumps({
                    "id": "x", "object": "chat.completion", "created": 0, "model": "slow",
                    "choices": [{"index": 0, "finish_reason": "stop", "message": {
                        "role": "assistant", "content": '{"decision": "IDLE"}'}}],
                    "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
                }).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def throughput(url: str, n_envs: int, steps: int, seed: int) -> dict:
    cfg = TrainConfig.from_dict({
        "algo": "dqn", "timesteps": steps, "seed": seed, "n_envs": n_envs,
        "reward": {"name": "combined"}, "checkpoint_every": 0, "progress_bar": False,
        "llm": {"backend": "openai", "prompt": "compact", "budget": 1.0, "cache": False,
                "options": {"base_url": url, "model": "slow"}}})
    out = Path(tempfile.mkdtemp()) / "run"
    summary = train(cfg, out, argv=["bench_vec"])
    wall = summary["wall_s"]  # the training loop itself, not building the envs and the model
    return {"n_envs": n_envs, "steps": summary["timesteps"], "wall_s": wall,
            "steps_per_s": round(summary["timesteps"] / wall, 2),
            "llm_requests": summary.get("llm_requests"), "llm_constraint": summary.get("llm_constraint")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delay-ms", type=float, default=200.0)
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=400, help="env steps of each run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.pop("OPENAI_API_KEY", None)  # a loopback server needs none
    server = SlowServer(args.delay_ms / 1000)
    try:
        one = throughput(server.url, 1, args.steps, args.seed)
        peak_one, server.peak = server.peak, 0
        many = throughput(server.url, args.n_envs, args.steps, args.seed)
        peak_many = server.peak
    finally:
        server.close()
    res = {"machine": f"{platform.machine()} {os.cpu_count()} cores", "delay_ms": args.delay_ms,
           "n_envs_1": {**one, "peak_in_flight": peak_one},
           f"n_envs_{args.n_envs}": {**many, "peak_in_flight": peak_many},
           "speedup": round(many["steps_per_s"] / one["steps_per_s"], 2)}
    print(json.dumps(res, indent=2) if args.json else
          f"n_envs 1: {one['steps_per_s']} steps/s; n_envs {args.n_envs}: {many['steps_per_s']} "
          f"steps/s; {res['speedup']}x (peak in flight {peak_one} vs {peak_many})")


if __name__ == "__main__":
    main()
