"""An OpenAI-compatible chat server on loopback that drives unlike every stand-in, at a fixed pace.

    python scripts/eager_server.py --delay-s 1.5 --port 8011     # serve until Ctrl-C

Each decision request is answered after ``--delay-s`` (what a few-billion-parameter model gives
on a CPU) with ``FASTER`` wherever the request's schema allows it, else ``IDLE``, else the first
action allowed: it accelerates wherever it may, which neither the rules driver nor the
look-ahead does in traffic. It reads the ``json_schema`` response format the ``openai`` backend
sends (the enum of the scene's available actions), serves requests in parallel as llama.cpp's
server with ``--parallel N`` or vLLM would, and counts requests and the most in flight at once.
``scripts/bench_pace.py`` and ``tests/test_pace.py`` run it in-process.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

PREFERENCE = ("FASTER", "IDLE")


def allowed_actions(body: dict[str, Any]) -> list[str]:
    """The decision enum of a request's JSON schema (``response_format``), if it has one."""
    fmt = body.get("response_format") or {}
    schema = (fmt.get("json_schema") or {}).get("schema") or fmt.get("schema") or {}
    prop = (schema.get("properties") or {}).get("decision") or {}
    return list(prop.get("enum") or [])


def eager_answer(body: dict[str, Any]) -> str:
    allowed = allowed_actions(body)
    for a in PREFERENCE:
        if not allowed or a in allowed:
            return a
    return allowed[0]


class EagerServer:
    """Chat completions after ``delay_s``: FASTER wherever allowed."""

    def __init__(self, delay_s: float, port: int = 0) -> None:
        self.delay_s, self.requests, self.in_flight, self.peak = delay_s, 0, 0, 0
        self.answers: dict[str, int] = {}
        lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def do_POST(self) -> None:  # noqa: N802
                n = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(n) or b"{}")
                with lock:
                    outer.requests += 1
                    outer.in_flight += 1
                    outer.peak = max(outer.peak, outer.in_flight)
                time.sleep(outer.delay_s)
                answer = eager_answer(body)
                with lock:
                    outer.in_flight -= 1
                    outer.answers[answer] = outer.answers.get(answer, 0) + 1
                data = json.dumps({
                    "id": "eager", "object": "chat.completion", "created": 0, "model": "eager",
                    "choices": [{"index": 0, "finish_reason": "stop", "message": {
                        "role": "assistant", "content": json.dumps({"decision": answer})}}],
                    "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
                }).encode()
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delay-s", type=float, default=1.5)
    ap.add_argument("--port", type=int, default=8011)
    a = ap.parse_args(argv)
    server = EagerServer(a.delay_s, a.port)
    print(f"serving {server.url} (answers after {a.delay_s} s)", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        server.close()


if __name__ == "__main__":
    main()
