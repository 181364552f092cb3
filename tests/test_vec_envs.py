"""``--n-envs``: several envs stepped together, their LLM requests in flight together."""

from __future__ import annotations

import csv
import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
import yaml

from offline_llmrl.config import RunError, TrainConfig
from offline_llmrl.models import default_model_path
from offline_llmrl.training import train

DQN_TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500}
PPO_TINY = {"policy_kwargs": {"net_arch": [8]}, "n_steps": 16, "batch_size": 16, "n_epochs": 1}


def _cfg(algo: str, backend: str, steps: int = 64, **llm: Any) -> TrainConfig:
    return TrainConfig.from_dict({
        "algo": algo, "timesteps": steps, "n_envs": 2, "checkpoint_every": 0,
        "progress_bar": False, "hyperparams": DQN_TINY if algo == "dqn" else PPO_TINY,
        "env_config": {"duration": 8},
        "reward": {"name": "combined" if backend != "none" else "env"},
        "llm": {"backend": backend, **llm}})


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "episodes.csv").open() as fh:
        return list(csv.DictReader(fh))


OFFLINE = ["none", "rules", "lookahead", "llama", "transformers"]


def _missing(backend: str) -> str | None:
    import importlib.util

    if backend in ("llama", "transformers") and not default_model_path().exists():
        return "bundled model not fetched"
    if backend == "transformers" and importlib.util.find_spec("transformers") is None:
        return "transformers extra not installed"
    return None


# every backend under DQN; PPO (whose buffer the same deferred labels reach) with one rule and
# one model backend, which keeps the matrix's time down
CASES = [("dqn", b) for b in OFFLINE] + [("ppo", b) for b in OFFLINE if b in ("rules", "llama")]


@pytest.mark.parametrize(("algo", "backend"), CASES)
@pytest.mark.slow
def test_two_envs_train_with_every_offline_backend(tmp_path, algo, backend):
    """Both envs' episodes land in one episodes.csv, every step of each has its decision, and
    ``timesteps`` counts the steps of both envs. The model backends run amortized (their
    default), one reward student for both envs."""
    if _missing(backend):
        pytest.skip(_missing(backend))
    llm = {"prompt": "adapter-default"} if backend == "llama" else {}
    if backend == "transformers":
        llm = {"prompt": "compact", "options": {"model": str(default_model_path())}}
    summary = train(_cfg(algo, backend, **llm), tmp_path / "run")
    assert summary["timesteps"] == 64
    rows = _rows(tmp_path / "run")
    # 8-step episodes from two envs: at least 4 finished between them in 64 steps
    assert len(rows) >= 4 and [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    if backend != "none":
        answered = [sum(int(r[f"from_{s}"]) for s in ("llm", "cache", "student", "stand_in", "none"))
                    for r in rows]
        assert answered == [int(r["length"]) for r in rows]
        assert all(int(r["llm_invalid"]) == 0 for r in rows)
    if backend in ("llama", "transformers"):
        assert summary["reward_student"]["steps"] == 64
    cfg = TrainConfig.from_dict(yaml.safe_load((tmp_path / "run" / "config.yml").read_text()))
    assert cfg.n_envs == 2


@pytest.mark.slow
def test_a_two_env_run_resumes_and_checkpoints_on_crossing(tmp_path):
    """Checkpoints fall where the step count crosses a multiple of --checkpoint-every (two
    steps per call here), and --resume continues the same two envs."""
    cfg = _cfg("dqn", "rules", steps=40)
    cfg.checkpoint_every = 15
    run = tmp_path / "run"
    train(cfg, run)
    names = sorted(p.name for p in (run / "checkpoints").glob("*.zip"))
    assert names == ["model_16_steps.zip", "model_30_steps.zip"]
    before = len(_rows(run))
    again = TrainConfig.from_dict(yaml.safe_load((run / "config.yml").read_text()))
    again.timesteps = 20
    summary = train(again, run, resume=True)
    assert summary["timesteps"] == 60 and len(_rows(run)) > before


class _CountingServer:
    """A chat endpoint that records the most requests in flight. ``expect(n)``: each answer is
    held until n requests are in flight together (a barrier, not a clock), so n envs whose
    requests overlap reach n however the machine schedules them; requests that do not overlap
    break the barrier after ``HOLD_S`` and are counted in ``stalled``."""

    HOLD_S = 20.0  # below the client's 30 s timeout; only a broken overlap waits this long

    def __init__(self) -> None:
        self.peak = self.in_flight = self.stalled = 0
        self.closing = False
        self.barrier = threading.Barrier(1)
        lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def do_POST(self) -> None:  # noqa: N802
                self.rfile.read(int(self.headers.get("Content-Length", 0)))
                with lock:
                    outer.in_flight += 1
                    outer.peak = max(outer.peak, outer.in_flight)
                barrier = outer.barrier
                if not barrier.broken:
                    try:
                        barrier.wait(outer.HOLD_S)
                    except threading.BrokenBarrierError:
                        with lock:
                            outer.stalled += not outer.closing
                with lock:
                    outer.in_flight -= 1
                body = json.dumps({"id": "x", "object": "chat.completion", "created": 0,
                                   "model": "m", "choices": [{"index": 0, "finish_reason": "stop",
                                   "message": {"role": "assistant",
                                               "content": '{"decision": "IDLE"}'}}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def expect(self, n: int) -> None:
        self.peak, self.closing, self.barrier = 0, False, threading.Barrier(n)

    def release(self) -> None:
        """Lets every held request through: the run is closing, nothing more will join."""
        self.closing = True
        self.barrier.abort()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.mark.parametrize("algo", ["dqn", "ppo"])
@pytest.mark.slow
def test_a_server_sees_the_requests_of_all_envs_at_once(tmp_path, monkeypatch, algo):
    """Four envs on a server backend: four requests in flight together; with one env, one."""
    from offline_llmrl.rewards.shaping import LLMRewardWrapper

    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    server = _CountingServer()
    close = LLMRewardWrapper.close

    def closing(env):  # the envs close when training ends: their last requests join no group
        server.release()
        close(env)

    monkeypatch.setattr(LLMRewardWrapper, "close", closing)
    try:
        peaks = {}
        for n in (1, 4):
            server.expect(n)
            cfg = _cfg(algo, "openai", steps=16 * n, budget=1.0, cache=False, prompt="compact",
                       options={"base_url": server.url, "model": "m"})
            cfg.n_envs = n
            summary = train(cfg, tmp_path / f"run{n}")
            assert summary["timesteps"] == 16 * n and summary["llm_failures"] == 0
            peaks[n] = server.peak
    finally:
        server.close()
    assert peaks == {1: 1, 4: 4} and server.stalled == 0


@pytest.mark.slow
def test_two_envs_share_one_reward_student_and_no_late_answer_is_lost(tmp_path):
    """The amortized reward with two envs on the bundled model: one student and one LLM budget
    over both envs' steps; every late answer is applied, none expires. That each one lands in
    the buffer column of the env that asked is read from the buffer in the next test."""
    if not default_model_path().exists():
        pytest.skip("bundled model not fetched")
    cfg = _cfg("dqn", "llama", steps=160, prompt="adapter-default", budget=0.2)
    cfg.hyperparams = {**DQN_TINY, "buffer_size": 1000}
    summary = train(cfg, tmp_path / "run")
    st = summary["reward_student"]
    assert summary["timesteps"] == 160 and st["steps"] == 160
    assert 0 < st["llm_calls"] <= 0.2 * 160 + 1
    assert st["deferred_expired"] == 0
    assert st["deferred_applied"] + st["from_llm"] + st["failed_calls"] >= st["llm_calls"] - 2
    assert (tmp_path / "run" / "reward_student.pt").is_file()


class _Columns:
    """Each env's paid reward per step with the buffer position SB3 stores it at, and each
    correction the env hands out, by env."""

    def __init__(self, envs):
        from stable_baselines3.common.callbacks import BaseCallback

        log = self

        class Callback(BaseCallback):
            def _on_step(self) -> bool:
                pos = self.model.replay_buffer.pos  # where this step's transitions go next
                for i, info in enumerate(self.locals["infos"]):
                    log.paid.append((i, envs[i].t, info["shaped_reward"], pos))
                return True

        self.paid, self.deltas, self.callback = [], {}, Callback()
        for i, env in enumerate(envs):
            take = env.take_corrections

            def logged(i=i, take=take):
                out = take()
                for t, d in out:
                    self.deltas[(i, t)] = self.deltas.get((i, t), 0.0) + d
                return out

            env.take_corrections = logged


@pytest.mark.slow
def test_late_answers_are_written_into_the_column_of_the_env_that_asked():
    """Two envs share one reward student; every answer comes late (conftest.Gated): each
    stored reward in column i is env i's paid reward plus env i's own corrections of that
    step, and both columns were corrected."""
    from conftest import Gated, budget_labeller
    from stable_baselines3 import DQN
    from stable_baselines3.common.vec_env import DummyVecEnv

    from offline_llmrl.prompts import PromptTemplate
    from offline_llmrl.rewards.shaping import make_shaped_env
    from offline_llmrl.rewards.student import RewardStudent
    from offline_llmrl.training import DeferredLabels

    template = PromptTemplate.load("default")
    backend = Gated()
    envs = [make_shaped_env("highway-fast-v0", {"duration": 10}, backend, "combined", template)
            for _ in range(2)]
    class Untaught(RewardStudent):
        def fit(self, steps: int = 30, batch: int = 64) -> None:
            """Never learns: its guesses stay unlike the LLM's, so late answers change rewards."""

    labeller = budget_labeller(backend, Untaught("t"), template, budget=0.5, audit=0.05,
                                 min_labels=0, confidence=1.01)  # the student answers; all unsure
    for env in envs:
        env.labeller = labeller
    backend.watch(envs[0])
    vec = DummyVecEnv([lambda e=e: e for e in envs])
    # random actions throughout: a late answer then often changes what the step is paid
    model = DQN("MlpPolicy", vec, seed=0, verbose=0, learning_starts=10, buffer_size=1000,
                policy_kwargs={"net_arch": [8]}, exploration_initial_eps=1.0,
                exploration_final_eps=1.0)
    deferred, cols = DeferredLabels(envs), _Columns(envs)
    model.learn(160, callback=[cols.callback, deferred])
    deferred.finish()
    vec.close()
    buf = model.replay_buffer
    assert {i for i, _ in cols.deltas} == {0, 1}, "both envs' answers came late"
    for col in (0, 1):  # corrections that change a reward, in each column
        assert sum(abs(d) > 1e-6 for (i, _), d in cols.deltas.items() if i == col) >= 3
    for i, t, paid, pos in cols.paid:
        want = paid + cols.deltas.get((i, t), 0.0)
        assert buf.rewards[pos, i] == pytest.approx(want, abs=1e-5), (i, t)
    assert deferred.applied == len(cols.deltas) and deferred.expired == 0


def test_bad_n_envs_is_one_line():
    with pytest.raises(RunError, match="--n-envs must be a whole number of envs"):
        TrainConfig.from_dict({"n_envs": 0}).validate()
