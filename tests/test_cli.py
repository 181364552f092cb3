"""The real command line in a subprocess: its outputs, and one-line errors for bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import pytest

from offline_llmrl.backends.rules import rank
from offline_llmrl.env import make_raw_env
from offline_llmrl.prompts import PromptTemplate, describe, variants
from offline_llmrl.scene import Scene

CLI = [sys.executable, "-m", "offline_llmrl.cli"]
HEADERS = ["Lane Information:", "Other Vehicles in all the Lanes:",
           "Safety Assessment for Lane Changes:", "Safety Assessment in Current Lane:"]
SEED, STEPS = 3, 2
AT = ["--seed", str(SEED), "--steps", str(STEPS)]
ENVS = ["highway-fast-v0", "highway-v0"]

OK = {
    "describe-json": ["describe", "--json", *AT],
    "describe-text": ["describe", *AT],
    "describe-prompt": ["describe", "--prompt", "default", *AT],
    "ask-json": ["ask", "--backend", "rules", "--json", "--mode", "two", *AT],
}
# name: (arguments, what the one error line must name)
BAD = {
    "train-backend": (["train", "--backend", "bogus", "--out", "{out}"],
                      ["unknown backend 'bogus'", "none", "rules", "llama", "openai"]),
    "train-reward": (["train", "--backend", "rules", "--reward", "bogus", "--out", "{out}"],
                     ["unknown reward 'bogus'", "env, absolute, next-best, combined"]),
    "train-algo": (["train", "--backend", "rules", "--algo", "bogus", "--out", "{out}"],
                   ["unknown algo 'bogus'", "dqn, ppo"]),
    "describe-env": (["describe", "--env", "bogus-v0"], ["unknown env 'bogus-v0'", *ENVS]),
    "train-prompt": (["train", "--backend", "rules", "--prompt", "bogus", "--out", "{out}"],
                     ["unknown prompt variant 'bogus'", *variants()]),
    "train-timesteps": (["train", "--backend", "rules", "--timesteps", "-5", "--out", "{out}"],
                        ["--timesteps", "positive", "-5"]),
    "train-existing": (["train", "--backend", "rules", "--out", "{run}"],
                       ["already holds files", "--resume"]),
    "evaluate-not-a-run": (["evaluate", "{not_a_run}"], ["not a run folder", "config.yml"]),
    "train-option": (["train", "--backend", "openai", "--base-url", "http://127.0.0.1:9/v1",
                      "--threads", "2", "--out", "{out}"],
                     ["the openai backend takes no option 'n_threads'", "model, base_url"]),
}


def _run(args: list[str], cwd, env) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + args, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def cli(tmp_path_factory, trained_run):
    """Every command of this module, two at a time in a scratch folder."""
    work = tmp_path_factory.mktemp("cli")
    env = {**os.environ, "OFFLINE_LLMRL_CACHE": str(work / "decisions.sqlite")}
    not_a_run = work / "not_a_run"
    not_a_run.mkdir()
    (not_a_run / "notes.txt").write_text("x")
    where = {"run": str(trained_run), "out": str(work / "out"), "not_a_run": str(not_a_run)}
    calls = {**OK, **{k: args for k, (args, _) in BAD.items()}}

    def files():
        return {str(p.relative_to(trained_run)): (p.stat().st_mtime_ns, p.read_bytes())
                for p in sorted(trained_run.rglob("*")) if p.is_file()}

    before = files()
    with ThreadPoolExecutor(2) as pool:
        futures = {k: pool.submit(_run, [a.format(**where) for a in args], work, env)
                   for k, args in calls.items()}
        results = {k: f.result() for k, f in futures.items()}
    return SimpleNamespace(results=results, work=work, out=work / "out", run_unchanged=(
        files() == before))


@pytest.fixture(scope="module")
def scene() -> Scene:
    """The scene the commands describe, computed in this process."""
    env = make_raw_env("highway-fast-v0", {})
    env.reset(seed=SEED)
    for _ in range(STEPS):
        env.step(1)
    s = Scene.from_env(env)
    env.close()
    return s


def _ok(cli, name) -> str:
    r = cli.results[name]
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    return r.stdout


@pytest.mark.slow
def test_describe_json(cli, scene):
    data = json.loads(_ok(cli, "describe-json"))
    assert set(data) == {"ego", "lanes", "safety", "available_actions"}
    assert set(data["ego"]) == {"lane", "x", "speed"}
    assert all(set(lv) == {"index", "ahead", "behind"} for lv in data["lanes"])
    assert set(data["safety"]) == {"lane_left", "lane_right", "accelerate", "keep_speed",
                                   "decelerate"}
    assert data == json.loads(json.dumps(scene.to_dict()))


@pytest.mark.slow
def test_describe_text(cli, scene):
    out = _ok(cli, "describe-text")
    positions = [out.index(h) for h in HEADERS]
    assert positions == sorted(positions)
    assert out == describe(scene) + "\n"


@pytest.mark.slow
def test_describe_prompt(cli, scene):
    out = _ok(cli, "describe-prompt")
    req = PromptTemplate.load("default").render(scene, None, "one")
    system, user = (m["content"] for m in req.messages)
    assert out == f"### system\n{system}\n\n### user\n{user}\n\n"
    assert out.index("### system") < out.index("### user")


@pytest.mark.slow
def test_ask_rules_json(cli, scene):
    data = json.loads(_ok(cli, "ask-json"))
    order = rank(scene)
    assert {"backend", "model", "best", "second", "raw", "scores", "latency_s", "cached",
            "valid"} <= set(data)
    assert (data["backend"], data["model"]) == ("rules", "rules-default")
    assert (data["best"], data["second"]) == (order[0], order[1])
    assert data["valid"] is True and data["cached"] is False


@pytest.mark.parametrize("name", sorted(BAD))
@pytest.mark.slow
def test_bad_input_is_one_error_line(cli, name):
    """Exit code 2, one ``error:`` line that names the valid choices, no traceback."""
    r = cli.results[name]
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ")
    for needle in BAD[name][1]:
        assert needle in lines[0], (needle, lines[0])
    assert r.stdout == ""


@pytest.mark.slow
def test_bad_input_writes_nothing(cli):
    """The existing run folder is untouched and no new run folder was started."""
    assert cli.run_unchanged
    assert not cli.out.exists()
    assert not (cli.work / "runs").exists()
