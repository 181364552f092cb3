"""The OpenAI adapter against a real llama.cpp server and against small faulty servers.

Every server listens on 127.0.0.1 only. The llama.cpp server tests skip when llama-cpp-python,
its server dependencies or the bundled model are missing; the fault tests need only openai.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("openai", reason="the openai backend needs `pip install openai`")

from offline_llmrl import build as build_mod  # noqa: E402
from offline_llmrl.actions import ACTIONS  # noqa: E402
from offline_llmrl.backends import BackendError, backend_from_name  # noqa: E402
from offline_llmrl.backends.openai_chat import NO_DECISION, OpenAIBackend  # noqa: E402
from offline_llmrl.env import make_raw_env  # noqa: E402
from offline_llmrl.experiments.llm_server import LlamaServer  # noqa: E402
from offline_llmrl.prompts import PromptTemplate  # noqa: E402
from offline_llmrl.scene import Scene  # noqa: E402
from offline_llmrl.training import TrainConfig, train  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "SmolLM2-135M-Instruct.Q4_1.gguf"
SERVER_DEPS = ("llama_cpp", "uvicorn", "fastapi", "sse_starlette", "starlette_context",
               "pydantic_settings")
TINY_HP = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 4, "buffer_size": 500}
# one short retry so a fault costs milliseconds; a timeout that a busy machine still meets
FAST_FAULTS = {"timeout_s": 5.0, "max_retries": 1, "backoff_s": 0.01, "backoff_max_s": 0.02}
SLOW_S, SLOW_TIMEOUT_S = 2.0, 0.2  # the slow server always answers past the client's timeout


def _missing_server_deps() -> list[str]:
    return [m for m in SERVER_DEPS if importlib.util.find_spec(m) is None]


_skip_no_server = pytest.mark.skipif(
    bool(_missing_server_deps()) or not MODEL.exists(),
    reason="the llama.cpp server needs "
           + ", ".join(_missing_server_deps() + ([] if MODEL.exists() else [str(MODEL)])))


def needs_llama_server(test: Any) -> Any:
    return pytest.mark.llama(_skip_no_server(test))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scene(seed: int = 0) -> Scene:
    env = make_raw_env("highway-fast-v0")
    env.reset(seed=seed)
    scene = Scene.from_env(env)
    env.close()
    return scene


def _request(mode: str = "one", seed: int = 0, variant: str = "compact"):
    return PromptTemplate.load(variant).render(_scene(seed), None, mode)


# ---- a real llama.cpp server ----


@pytest.fixture(scope="module")
def llama_server(tmp_path_factory) -> Iterator[LlamaServer]:
    """The grid's own server class (``--llm-server auto``) on the bundled base model."""
    with LlamaServer(MODEL, None, tmp_path_factory.mktemp("server") / "llm-server.log",
                     timeout_s=120) as server:
        yield server


@pytest.mark.slow
def test_a_server_whose_port_was_taken_meanwhile_starts_on_another(tmp_path, monkeypatch):
    """The free port is picked before the server binds it; a process that takes it in between
    makes the server exit with "address already in use", and it is started again elsewhere."""
    from offline_llmrl.experiments import llm_server

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        busy = taken.getsockname()[1]
        ports = iter([busy, free_port()])
        monkeypatch.setattr(llm_server, "_free_port", lambda: next(ports))
        log = tmp_path / "llm-server.log"
        monkeypatch.setenv("OFFLINE_LLMRL_THREADS", "1")
        with LlamaServer(MODEL, None, log, timeout_s=120) as server:
            assert f":{busy}/" not in server.url
            # no threads given: the in-process backend's setting, not every core
            args = list(server.proc.args)
            assert args[args.index("--n_threads") + 1] == "1"
            urllib.request.urlopen(f"{server.url}/models", timeout=5).close()
        assert "address already in use" in log.read_text(errors="replace").lower()


@needs_llama_server
def test_a_bad_thread_setting_stops_the_server_before_it_starts(tmp_path, monkeypatch):
    monkeypatch.setenv("OFFLINE_LLMRL_THREADS", "two")
    log = tmp_path / "llm-server.log"
    with pytest.raises(BackendError, match="OFFLINE_LLMRL_THREADS='two' is not a thread count"):
        LlamaServer(MODEL, None, log).start()
    assert not log.exists()


def _cli_env(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ, OFFLINE_LLMRL_CACHE=str(tmp_path / "cache.sqlite"))
    env.pop("OPENAI_API_KEY", None)  # a loopback server needs none
    env.pop("OPENAI_BASE_URL", None)
    return env


def _cli(*args: str, tmp_path: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("offline-llmrl")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "offline_llmrl.cli"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, env=_cli_env(tmp_path),
                          timeout=300)


def _answer_regex(mode: str, allowed: tuple[str, ...]) -> re.Pattern:
    a = "(" + "|".join(allowed) + ")"
    if mode == "one":
        return re.compile(r'\{"decision": "' + a + r'"\}')
    return re.compile(r'\{"decision1": "' + a + r'", "decision2": "' + a + r'"\}')


@needs_llama_server
@pytest.mark.slow
def test_ask_cli_against_llama_server(llama_server: LlamaServer, tmp_path: Path) -> None:
    # the compact prompt: a small model's cost is its prompt tokens
    res = _cli("ask", "--backend", "openai", "--base-url", llama_server.url, "--json",
               "--prompt", "compact", tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["backend"] == "openai" and out["valid"] is True
    assert out["best"] in ACTIONS
    assert out["model"].endswith("@" + llama_server.url)


@needs_llama_server
@pytest.mark.parametrize("mode", ["one", "two"])
@pytest.mark.slow
def test_llama_server_takes_the_schema_form_it_knows(llama_server: LlamaServer, mode: str,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Detection against the real server: llama-cpp-python's rejects OpenAI's ``json_schema``
    form and takes ``json_object`` with a schema, whose enum holds the available actions."""
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    b = OpenAIBackend(base_url=llama_server.url)
    req = _request(mode)
    d = b.decide(req)
    # only the schema makes a 135M model answer exactly this JSON, with available actions
    assert _answer_regex(mode, req.allowed).fullmatch(d.raw), d.raw
    assert d.valid and d.best in req.allowed
    assert (d.second in req.allowed) if mode == "two" else d.second is None
    assert b.constraint == "json_object" and b.summary()["constraint"] == "json_object"
    assert b.stats["constraint_rejected"] == 1 and b.stats["grammar_rejected"] == 0
    assert b.stats["failures"] == 0
    b.decide(req)  # detected once: the next call goes straight to the form that works
    assert b.stats["constraint_rejected"] == 1


@needs_llama_server
@pytest.mark.parametrize("mode", ["one", "two"])
@pytest.mark.slow
def test_grammar_reaches_llama_server(llama_server: LlamaServer, mode: str,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    b = OpenAIBackend(base_url=llama_server.url, constrain="grammar")
    req = _request(mode)
    d = b.decide(req)
    # only the grammar makes a 135M model answer exactly this JSON
    assert _answer_regex(mode, req.allowed).fullmatch(d.raw), d.raw
    assert d.valid and d.best in req.allowed
    assert (d.second in req.allowed) if mode == "two" else d.second is None
    assert b.constraint == "grammar"
    assert b.stats["grammar_rejected"] == 0 and b.stats["failures"] == 0


@needs_llama_server
@pytest.mark.slow
def test_train_cli_against_llama_server(llama_server: LlamaServer, tmp_path: Path) -> None:
    (tmp_path / "hp.yaml").write_text(json.dumps(TINY_HP))
    # an empty two-lane road: scenes repeat, so the decision cache answers most of the 40 steps
    (tmp_path / "env.yaml").write_text(
        json.dumps({"duration": 10, "lanes_count": 2, "vehicles_count": 0}))
    run = tmp_path / "run"
    res = _cli("train", "--backend", "openai", "--base-url", llama_server.url,
               "--prompt", "compact", "--env-config", str(tmp_path / "env.yaml"),
               "--warmup-labels", "0",  # no warm-up: each step waits for the server instead
               "--hyperparams", str(tmp_path / "hp.yaml"), "--timesteps", "40", "--no-progress",
               "--checkpoint-every", "0", "--out", str(run), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["timesteps"] == 40
    assert summary["llm_constraint"] == "json_object"  # detected once, recorded for the run
    rows = _rows(run)
    assert rows and all(int(r["llm_invalid"]) == 0 for r in rows)
    assert (tmp_path / "cache.sqlite").exists()


@needs_llama_server
@pytest.mark.slow
def test_server_stopped_mid_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    server = LlamaServer(MODEL, None, tmp_path / "llm-server.log", timeout_s=120)
    server.start()
    real_decide = OpenAIBackend.decide
    calls = {"n": 0}

    def decide(self: OpenAIBackend, request: Any):
        calls["n"] += 1
        if calls["n"] == 3:
            server.stop()  # the server goes away between two steps
        return real_decide(self, request)

    monkeypatch.setattr(OpenAIBackend, "decide", decide)
    try:
        # a real model may take a while per answer on a busy machine: no short timeout here
        backend, summary = _train(tmp_path, server.url, "fallback", timesteps=10,
                                  faults={**FAST_FAULTS, "timeout_s": 120.0})
    finally:
        server.stop()
    assert summary["timesteps"] == 10
    # 10 steps and the state the run stops in: each decision is asked as soon as its state is
    # reached, before the run knows it ends there
    assert backend.stats["calls"] == 11 and backend.stats["failures"] == 9
    assert backend.stats["errors"] == 9 and backend.stats["retries"] == 9
    rows = _rows(tmp_path / "run")
    assert sum(int(r["llm_invalid"]) for r in rows) >= 1
    assert int(rows[0]["llm_invalid"]) < int(rows[0]["length"])  # the first calls were answered
    with pytest.raises(BackendError, match="APIConnectionError"):
        OpenAIBackend(base_url=server.url, on_error="fail", **FAST_FAULTS).decide(_request())


# ---- small servers of the test's own: slow, junk, 500, 429, no grammar ----

JUNK = "Lorem ipsum dolor sit amet, the road is wide and blue."


def completion(text: str) -> dict[str, Any]:
    return {"id": "chatcmpl-test", "object": "chat.completion", "created": 0, "model": "test",
            "choices": [{"index": 0, "finish_reason": "stop",
                         "message": {"role": "assistant", "content": text}}],
            "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}}


class FakeServer:
    """A chat-completions endpoint with one behaviour; records each request body."""

    def __init__(self, behaviour: str) -> None:
        self.behaviour = behaviour
        self.bodies: list[dict[str, Any]] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def do_POST(self) -> None:  # noqa: N802
                n = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(n) or b"{}")
                outer.bodies.append(body)
                try:
                    outer.respond(self, body)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up first, as it should

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.faults = dict(FAST_FAULTS, timeout_s=SLOW_TIMEOUT_S if behaviour == "slow" else 5.0)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def respond(self, h: BaseHTTPRequestHandler, body: dict[str, Any]) -> None:
        b = self.behaviour
        if b == "slow":
            time.sleep(SLOW_S)
            self._send(h, 200, completion('{"decision": "IDLE"}'))
        elif b == "junk":
            self._send(h, 200, completion(JUNK))
        elif b == "notjson":
            self._send(h, 200, b"<html>proxy error</html>", "text/html")
        elif b == "500":
            self._send(h, 500, {"error": {"message": "model crashed", "type": "server_error"}})
        elif b == "429":
            self._send(h, 429, {"error": {"message": "slow down", "type": "rate_limit"}},
                       headers={"Retry-After": "0"})
        elif b.startswith("say:"):
            self._send(h, 200, completion(b[len("say:"):]))
        elif b == "noconstraint":  # takes neither a response format nor a grammar
            if "grammar" in body or "response_format" in body:
                self._send(h, 400, {"error": {"message": "Unrecognized request argument",
                                              "type": "invalid_request_error"}})
            else:
                self._send(h, 200, completion('Final Answer: "decision": {"SLOWER"}'))
        elif b == "nogrammar":
            if "grammar" in body:
                self._send(h, 400, {"error": {"message": "Unrecognized request argument: grammar",
                                              "type": "invalid_request_error"}})
            else:
                self._send(h, 200, completion('Final Answer: "decision": {"SLOWER"}'))
        else:
            raise AssertionError(b)

    @staticmethod
    def _send(h: BaseHTTPRequestHandler, status: int, payload: Any, ctype: str = "application/json",
              headers: dict[str, str] | None = None) -> None:
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        h.send_response(status)
        h.send_header("Content-Type", ctype)
        h.send_header("Content-Length", str(len(data)))
        for k, v in (headers or {}).items():
            h.send_header(k, v)
        h.end_headers()
        h.wfile.write(data)

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def fake(request: pytest.FixtureRequest) -> Iterator[FakeServer]:
    server = FakeServer(request.param)
    yield server
    server.close()


def _train(tmp_path: Path, url: str, on_error: str, reward: str = "combined",
           timesteps: int = 12, faults: dict[str, Any] | None = None
           ) -> tuple[OpenAIBackend, dict[str, Any]]:
    """A tiny in-process run; returns the backend it built (for its stats) and the summary."""
    built: list[Any] = []
    real = build_mod.backend_from_name

    def capture(name: str, **options: Any):
        built.append(real(name, **options))
        return built[-1]

    faults = FAST_FAULTS if faults is None else faults
    cfg = TrainConfig.from_dict(dict(
        backend="openai", reward=reward, timesteps=timesteps, prompt="compact",
        env_config={"duration": 4}, hyperparams=dict(TINY_HP),
        backend_options={"base_url": url, "on_error": on_error, **faults},
        cache=False, checkpoint_every=0, progress_bar=False))
    old = build_mod.backend_from_name
    build_mod.backend_from_name = capture
    try:
        summary = train(cfg, tmp_path / "run", argv=["test"])
    finally:
        build_mod.backend_from_name = old
    return built[0], summary


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "episodes.csv").open() as fh:
        return list(csv.DictReader(fh))


FAULTS = ["slow", "junk", "notjson", "500", "429"]


@pytest.mark.parametrize("fake", FAULTS, indirect=True)
@pytest.mark.slow
def test_training_survives_faulty_server(fake: FakeServer, tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    backend, summary = _train(tmp_path, fake.url, "fallback", faults=fake.faults)
    assert summary["timesteps"] == 12 and summary["episodes"] >= 2
    st = backend.stats
    # 12 steps, and the state the run stops in: its request was made when the state was
    # reached, and close() waits for it
    n = st["calls"]
    assert n == 13 and st["failures"] == n
    if fake.behaviour in ("junk", "notjson"):
        assert st["invalid"] == n and st["retries"] == 0
    else:
        assert st["errors"] == n and st["retries"] == n  # one retry each, then the fallback
    rows = _rows(tmp_path / "run")
    # every step's decision failed: each finished episode counts all its steps as invalid
    assert all(int(r["llm_invalid"]) == int(r["length"]) for r in rows)
    # the rules stood in: the agent still got an LLM-shaped reward
    assert all(r["llm_agreement"] not in ("", "nan") for r in rows)


@pytest.mark.parametrize("fake", FAULTS, indirect=True)
@pytest.mark.slow
def test_on_error_fail_raises(fake: FakeServer, tmp_path: Path,
                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(BackendError, match="openai backend"):
        _train(tmp_path, fake.url, "fail", faults=fake.faults)


@pytest.mark.parametrize("fake", ["junk"], indirect=True)
@pytest.mark.slow
def test_on_error_zero_gives_no_llm_reward(fake: FakeServer, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    b = OpenAIBackend(base_url=fake.url, on_error="zero", **FAST_FAULTS)
    d = b.decide(_request())
    assert d.best == NO_DECISION and not d.valid and d.raw == JUNK and "error" in d.extra
    backend, _ = _train(tmp_path, fake.url, "zero", reward="absolute")
    rows = _rows(tmp_path / "run")
    assert rows and all(float(r["shaped_return"]) == 0.0 for r in rows)
    assert all(int(r["llm_invalid"]) == int(r["length"]) for r in rows)
    # 12 steps, and the state the run stops in (close() waits for its request)
    assert backend.stats["failures"] == backend.stats["calls"] == 13


@pytest.mark.parametrize("fake", ["500"], indirect=True)
def test_invalid_decisions_are_not_cached(fake: FakeServer, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    from offline_llmrl.cache import CachedBackend, DecisionCache

    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    cache = DecisionCache(tmp_path / "c.sqlite")
    b = CachedBackend(OpenAIBackend(base_url=fake.url, on_error="zero", **FAST_FAULTS), cache)
    assert b.decide(_request()).best == NO_DECISION
    assert len(cache) == 0


@pytest.mark.parametrize("fake", ["noconstraint"], indirect=True)
def test_grammar_dropped_after_400(fake: FakeServer, monkeypatch: pytest.MonkeyPatch) -> None:
    """A server that rejects every constraint: each form is tried once, in order, then free
    text and the parser from then on."""
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    b = OpenAIBackend(base_url=fake.url, **FAST_FAULTS)
    first, second = b.decide(_request()), b.decide(_request("two"))
    # the paper's answer form parses; the grammar was tried once, then never sent again

    def form(body: dict[str, Any]) -> str:
        if "response_format" in body:
            return body["response_format"]["type"]
        return "grammar" if "grammar" in body else "none"

    assert first.valid and first.best == "SLOWER" and second.valid
    assert [form(body) for body in fake.bodies] == [
        "json_schema", "json_object", "grammar", "none", "none"]
    assert b.constraint == "none" and b.stats["constraint_rejected"] == 3
    assert b.stats["grammar_rejected"] == 1 and b.stats["failures"] == 0
    assert fake.bodies[0]["messages"] == _request().messages
    assert fake.bodies[0]["temperature"] == 0.0


@pytest.mark.slow
def test_no_key_fails_before_training(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    with pytest.raises(BackendError, match="OPENAI_API_KEY.*--base-url"):
        backend_from_name("openai")
    with pytest.raises(BackendError, match="OPENAI_API_KEY"):
        backend_from_name("openai", base_url="http://192.0.2.1:8000/v1")  # not loopback: needs a key
    with pytest.raises(BackendError, match="OPENAI_API_KEY"):
        train(TrainConfig.from_dict(dict(backend="openai", reward="absolute", timesteps=20,
                                         hyperparams=TINY_HP, progress_bar=False, cache=False,
                                         checkpoint_every=0)),
              tmp_path / "run", argv=["test"])
    assert not (tmp_path / "run" / "model.zip").exists()
    assert backend_from_name("openai", base_url="http://localhost:9/v1").model_id.endswith("localhost:9/v1")
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.1:9/v1")
    assert backend_from_name("openai").base_url == "http://127.0.0.1:9/v1"
    with pytest.raises(BackendError, match="on_error"):
        backend_from_name("openai", base_url="http://127.0.0.1:9/v1", on_error="retry")


def _judge_messages() -> tuple[Any, list[dict[str, str]]]:
    from offline_llmrl.rewards.episode import Episode
    from offline_llmrl.rewards.episode_text import describe_episode
    from offline_llmrl.rewards.objectives import Objective

    obj = Objective.load("conservative")
    ep = Episode(dt=1.0, lanes_count=3, start_lane=1, start_speed=25.0)
    return ep, obj.messages(describe_episode(ep))


@pytest.mark.parametrize(("fake", "yes", "valid"), [
    ("say:The agent kept a safe distance; no collisions. Answer: yes", True, True),
    ("say:Hard to say.", False, False)], indirect=["fake"])
def test_llm_judge_over_a_server_reads_free_text_with_parser_g(fake: FakeServer, yes: bool,
                                                              valid: bool) -> None:
    from offline_llmrl.rewards.judges import LLMJudge
    from offline_llmrl.rewards.objectives import read_yes_no_grammar

    ep, msgs = _judge_messages()
    judge = LLMJudge(backend_from_name("openai", model="m", base_url=fake.url, **fake.faults))
    v = judge.judge(ep, msgs)
    assert (v.yes, v.valid, v.judge) == (yes, valid, f"openai-m@{fake.url}")
    body = fake.bodies[-1]
    assert body["model"] == "m" and body["messages"] == msgs and body["temperature"] == 0
    assert body["grammar"] == read_yes_no_grammar()  # a loopback server gets the grammar


@pytest.mark.parametrize("fake", ["500"], indirect=True)
def test_llm_judge_follows_the_backends_error_policy(fake: FakeServer) -> None:
    from offline_llmrl.rewards.judges import LLMJudge, RulesJudge
    from offline_llmrl.rewards.objectives import Objective

    ep, msgs = _judge_messages()
    rules = RulesJudge(Objective.load("conservative").rule, "conservative")

    def judge(on_error: str) -> LLMJudge:
        b = backend_from_name("openai", base_url=fake.url, on_error=on_error, **fake.faults)
        return LLMJudge(b, fallback=rules)

    v = judge("fallback").judge(ep, msgs)
    assert v.yes == rules.judge(ep).yes and not v.valid and v.judge == "rules-conservative"
    assert "HTTP 500 after 2 attempt(s)" in v.raw
    zero = judge("zero").judge(ep, msgs)
    assert not zero.yes and not zero.valid
    with pytest.raises(BackendError, match="openai backend at .*HTTP 500"):
        judge("fail").judge(ep, msgs)
    assert sum(b["messages"] == msgs for b in fake.bodies) == 6  # two attempts per call


@pytest.mark.parametrize("fake", ["say:Yes, smooth and safe."], indirect=True)
@pytest.mark.slow
def test_proxy_training_with_a_server_judge(fake: FakeServer, tmp_path: Path) -> None:
    cfg = TrainConfig.from_dict({
        "timesteps": 12, "env_config": {"duration": 4}, "hyperparams": dict(TINY_HP),
        "checkpoint_every": 0, "progress_bar": False,
        "reward": {"name": "proxy"},
        "llm": {"backend": "openai", "cache": False,
                "options": {"base_url": fake.url, "model": "local", **fake.faults}}})
    summary = train(cfg, tmp_path / "run", argv=["test"])
    rows = _rows(tmp_path / "run")
    assert summary["episodes"] == len(rows) >= 1
    assert {float(r["shaped_return"]) for r in rows} == {1.0}
    assert fake.bodies and all(b["model"] == "local" for b in fake.bodies)


@pytest.mark.parametrize("fake", ["nogrammar"], indirect=True)
def test_a_server_that_takes_the_schema_gets_the_enum_of_available_actions(
        fake: FakeServer, monkeypatch: pytest.MonkeyPatch) -> None:
    """vLLM's way: OpenAI's ``json_schema`` response format, ``decision`` an enum of the
    scene's available actions, and no grammar field."""
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    b = OpenAIBackend(base_url=fake.url, **FAST_FAULTS)
    req = _request("two")
    b.decide(req)
    body = fake.bodies[0]
    assert "grammar" not in body and b.constraint == "json_schema"
    schema = body["response_format"]["json_schema"]["schema"]
    assert body["response_format"]["type"] == "json_schema"
    assert schema["required"] == ["decision1", "decision2"]
    assert schema["properties"]["decision1"]["enum"] == list(req.allowed)
    assert schema["additionalProperties"] is False


@pytest.mark.parametrize("fake", ['say:{"decision": "LANE_RIGHT"}'], indirect=True)
def test_an_answer_the_scene_does_not_offer_is_invalid(fake: FakeServer,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    req = _request()
    assert "LANE_RIGHT" not in req.allowed
    b = OpenAIBackend(base_url=fake.url, on_error="zero", **FAST_FAULTS)
    d = b.decide(req)
    assert not d.valid and b.stats["invalid"] == 1
    assert "LANE_RIGHT is not available here" in d.extra["error"]


def test_unknown_constrain_names_the_choices(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(BackendError, match="choose one of auto, json_schema, json_object, grammar"):
        OpenAIBackend(base_url="http://127.0.0.1:9/v1", constrain="xml")
