"""Nothing lost, nothing silently wrong: a killed run resumes, bad input is one line, and no
scene the envs can make breaks the prompt or the rules."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from offline_llmrl.backends.rules import RulesBackend
from offline_llmrl.env import default_config, env_ids, make_raw_env
from offline_llmrl.prompts import PromptTemplate, variants
from offline_llmrl.scene import Scene

CLI = [sys.executable, "-m", "offline_llmrl.cli"]
TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 5000}


def _env(tmp_path: Path) -> dict[str, str]:
    return {**os.environ, "OFFLINE_LLMRL_CACHE": str(tmp_path / "decisions.sqlite")}


def _cli(args: list[str], tmp_path: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + args, env=_env(tmp_path), capture_output=True, text=True,
                          timeout=timeout, cwd=tmp_path)


def _rows(path: Path) -> list[dict[str, str]]:
    import csv

    with path.open() as fh:
        return list(csv.DictReader(fh))


def _default_sigint() -> None:
    # a suite started in the background (`cmd &`) ignores SIGINT, and children inherit that;
    # the command under test gets Ctrl-C as a terminal would deliver it
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args: list[str], tmp_path: Path) -> subprocess.Popen:
    return subprocess.Popen(CLI + args, env=_env(tmp_path), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)


def _wait_for(path: Path, proc: subprocess.Popen, timeout_s: float = 240.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout_s, f"{path} never appeared"
        time.sleep(0.1)


@pytest.fixture
def hp_file(tmp_path: Path) -> Path:
    path = tmp_path / "hp.yml"
    path.write_text(yaml.safe_dump(TINY))
    return path


@pytest.mark.slow
def test_a_killed_run_resumes_from_its_last_checkpoint_with_its_replay_buffer(tmp_path, hp_file):
    run = tmp_path / "run"
    proc = _start(["train", "--backend", "rules", "--timesteps", "100000", "--checkpoint-every",
                   "100", "--hyperparams", str(hp_file), "--no-progress", "--out", str(run)],
                  tmp_path)
    _wait_for(run / "checkpoints" / "model_300_steps.json", proc)
    time.sleep(0.5)  # into the next stretch between checkpoints
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (run / "model.zip").exists()
    steps = max(json.loads(p.read_text())["timesteps"]
                for p in (run / "checkpoints").glob("*.json")
                if (run / "checkpoints" / p.name.replace(".json", ".zip")).exists())
    res = _cli(["train", "--resume", str(run), "--timesteps", "50", "--no-progress"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert f"resuming from the checkpoint at step {steps}" in res.stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["timesteps"] == steps + 50
    rows = _rows(run / "episodes.csv")
    before = [r for r in rows if int(r["timesteps"]) <= steps]
    assert before and rows[:len(before)] == before  # nothing past the checkpoint before the resume
    from stable_baselines3.common.save_util import load_from_pkl

    buffer = load_from_pkl(run / "replay_buffer.pkl")
    # the checkpoint's buffer, continued, not refilled from 0; SB3 calls callbacks before it
    # stores the step's transition, so a checkpoint at step N holds N - 1 of them
    assert buffer.pos == steps - 1 + 50


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["ctrl_c", "sigterm"])
@pytest.mark.slow
def test_an_interrupt_saves_the_model_and_exits(tmp_path, hp_file, sig, code):
    """Ctrl-C exits 130 and ``kill PID`` 143; either way the model is saved for --resume."""
    run = tmp_path / "run"
    proc = _start(["train", "--backend", "rules", "--timesteps", "100000", "--checkpoint-every",
                   "100", "--hyperparams", str(hp_file), "--no-progress", "--out", str(run)],
                  tmp_path)
    _wait_for(run / "checkpoints" / "model_100_steps.json", proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert (run / "model.zip").is_file() and "--resume" in err
    assert json.loads((run / "summary.json").read_text())["interrupted"] is True


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl_c", "sigterm"])
def test_a_signal_during_a_save_waits_for_the_save(tmp_path, sig):
    """A checkpoint's save is written whole, and the interrupt arrives after it (one inside
    torch's zip writer left a half-written file whose error replaced the interrupt)."""
    from offline_llmrl.errors import Terminated
    from offline_llmrl.training import _save_atomic

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals reach the main thread only")
    def terminate(*_: object) -> None:  # as the CLI's own SIGTERM handler does
        raise Terminated

    # both handlers as the CLI runs with them: whatever an earlier test in this worker left
    # (a library may take SIGINT over) is no part of what is tested
    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, terminate),
                signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler)}
    path = tmp_path / "model.zip"

    def save(tmp: Path) -> None:
        os.kill(os.getpid(), sig)  # lands mid-save
        time.sleep(0.05)
        tmp.write_text("whole")

    try:
        with pytest.raises(KeyboardInterrupt):
            _save_atomic(save, path)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
    assert path.read_text() == "whole" and not path.with_name("model.zip.tmp").exists()


@pytest.mark.slow
def test_a_folder_left_by_a_failed_start_is_used_without_complaint(tmp_path, hp_file):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yml").write_text("backend: rules\n")  # what an older failed start left
    (run / "command.txt").write_text("offline-llmrl train\n")
    res = _cli(["train", "--backend", "rules", "--timesteps", "30", "--hyperparams", str(hp_file),
                "--checkpoint-every", "0", "--no-progress", "--out", str(run)], tmp_path)
    assert res.returncode == 0, res.stderr
    assert (run / "model.zip").is_file()
    assert yaml.safe_load((run / "config.yml").read_text())["llm"]["backend"] == "rules"
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "notes.txt").write_text("mine")
    res = _cli(["train", "--backend", "rules", "--out", str(tmp_path / "notes")], tmp_path)
    assert res.returncode == 2 and "already holds files" in res.stderr


BAD = {
    "config-type": (["train", "--backend", "rules", "--env-config", "{bad_type}", "--out", "{out}"],
                    "highway-fast-v0 config lanes_count: expected a number (default 3), got 'abc'"),
    "config-typo": (["train", "--backend", "rules", "--env-config", "{typo}", "--out", "{out}"],
                    "has no config key 'lane_count'; did you mean 'lanes_count'?"),
    "hyperparams": (["train", "--backend", "rules", "--hyperparams", "{hp_typo}", "--out", "{out}"],
                    "DQN takes no 'learning_rat'; did you mean 'learning_rate'?"),
    "nan-weight": (["train", "--backend", "rules", "--c", "nan", "--out", "{out}"],
                   "--a/--b/--c: c must be a finite number, got nan"),
    "threads": (["train", "--backend", "llama", "--threads", "-3", "--out", "{out}"],
                "the llama backend's n_threads must be a number above 0, got -3"),
    "seed": (["ask", "--seed", "-1"], "--seed must be >= 0, got -1"),
    "out": (["train", "--backend", "rules", "--out", "{unwritable}"], "cannot make the run folder"),
    "cache": (["ask", "--backend", "llama"], "is not a decision cache"),
    "env": (["train", "--env", "racetrack-v0", "--backend", "rules", "--out", "{out}"],
            "racetrack-v0 acts with continuous actions (Box("),
}


@pytest.mark.parametrize("case", sorted(BAD))
@pytest.mark.slow
def test_bad_input_is_one_line_exit_2_and_no_folder(tmp_path, case):
    args, words = BAD[case]
    files = {"bad_type": "lanes_count: abc\n", "typo": "lane_count: 5\n",
             "hp_typo": "learning_rat: 0.1\n"}
    where = {"out": str(tmp_path / "out"), "unwritable": str(tmp_path / "file" / "run")}
    (tmp_path / "file").write_text("a file, not a folder")
    for name, text in files.items():
        (tmp_path / f"{name}.yml").write_text(text)
        where[name] = str(tmp_path / f"{name}.yml")
    env = _env(tmp_path)
    if case == "cache":
        Path(env["OFFLINE_LLMRL_CACHE"]).write_text("not a database " * 100)
    res = subprocess.run(CLI + [a.format(**where) for a in args], env=env, capture_output=True,
                         text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_every_offered_env_trains_end_to_end(tmp_path, hp_file):
    """Each id `train --env` accepts runs a few steps of a shaped DQN and evaluates."""
    from offline_llmrl.config import TrainConfig
    from offline_llmrl.evaluation import evaluate_run
    from offline_llmrl.training import train

    for env_id in env_ids():
        short = {"duration": 4} if "duration" in default_config(env_id) else {}
        cfg = TrainConfig.from_dict({"env_id": env_id, "timesteps": 12, "hyperparams": TINY,
                                     "checkpoint_every": 0, "progress_bar": False,
                                     "env_config": short})
        out = tmp_path / env_id
        summary = train(cfg, out, argv=["test"])
        assert summary["timesteps"] == 12
        assert evaluate_run(out, episodes=1)["episodes"] == 1


@pytest.mark.slow
def test_fuzzed_scenes_never_break_the_prompts_or_the_rules():
    """1,000 seeded states: 1-8 lanes, 0-100 vehicles, every offered env, every prompt variant
    in both answer modes, decided by the rules backend. The simulation runs at 2 Hz, two frames
    a step (the lowest the intersection's regulation allows): stepping the traffic is the cost
    here (at 5 Hz four fifths of the test's time, the exit env half a second a step with 100
    vehicles), and the test is about the scenes, not the dynamics."""
    rng = random.Random(0)
    templates = [PromptTemplate.load(v) for v in variants()]
    rules = RulesBackend()
    envs: dict[tuple, object] = {}
    seen_envs: set[str] = set()
    lane_counts: set[int] = set()
    empty = busy = 0  # states with no neighbour in view, and with one in every lane
    n = 0
    while n < 1000:
        env_id = rng.choice(env_ids())
        keys = default_config(env_id)
        lanes = (2, 3, 5, 8) if env_id.startswith("exit") else (1, 2, 3, 5, 8)  # exit: >= 2
        config = {k: v for k, v in (("lanes_count", rng.choice(lanes)),
                                    ("vehicles_count", rng.choice((0, 30, 100))),
                                    ("duration", 12), ("simulation_frequency", 2)) if k in keys}
        key = (env_id, *sorted(config.items()))
        if key not in envs:
            envs[key] = make_raw_env(env_id, config)
        env = envs[key]
        env.reset(seed=rng.randrange(1 << 20))
        for _ in range(rng.randrange(1, 12)):
            scene = Scene.from_env(env)
            seen_envs.add(env_id)
            if env_id.startswith("highway"):
                lane_counts.add(len(scene.lanes))
            views = [v for lv in scene.lanes for v in (lv.ahead, lv.behind)]
            empty += all(v is None for v in views)
            busy += all(lv.ahead or lv.behind for lv in scene.lanes)
            for tpl in templates:
                for mode in ("one", "two"):
                    req = tpl.render(scene, rng.choice((None, "IDLE", "FASTER")), mode)
                    text = "\n".join(m["content"] for m in req.messages)
                    assert "{{" not in text and "}}" not in text, (tpl.name, text)
                    scene_text = req.messages[-1]["content"]
                    missing = [a for a in scene.available_actions if a not in scene_text]
                    assert not missing, (tpl.name, missing, scene_text)
                    d = rules.decide(req)
                    assert d.valid and d.best in scene.available_actions
                    if mode == "two":
                        assert d.second in scene.available_actions
                        assert d.second != d.best or len(scene.available_actions) == 1
            n += 1
            _, _, term, trunc, _ = env.step(rng.randrange(env.action_space.n))
            if term or trunc:
                break
    for env in envs.values():
        env.close()
    # the states span what the docstring promises
    assert seen_envs == set(env_ids())
    assert lane_counts == {1, 2, 3, 5, 8}
    assert empty >= 50 and busy >= 50, (empty, busy)


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.slow
def test_sigterm_to_a_grid_stops_its_workers(tmp_path, hp_file):
    """A grid killed with SIGTERM while two cells train leaves no worker running."""
    grid = tmp_path / "long.yml"
    grid.write_text(yaml.safe_dump({
        "name": "long", "seeds": [0], "episodes": 1,
        "defaults": {"timesteps": 100000, "llm": {"backend": "rules"},
                     "reward": {"name": "combined"}, "checkpoint_every": 0},
        "hyperparams": TINY,
        "cells": [{"name": "a"}, {"name": "b", "reward": {"name": "absolute"}}]}))
    out = tmp_path / "out"
    proc = _start(["experiment", str(grid), "--out", str(out), "--jobs", "2", "--no-video"],
                  tmp_path)
    for cell in ("a", "b"):
        _wait_for(out / "cells" / f"{cell}__seed0" / "episodes.csv", proc)
    workers = [p for p in _children(proc.pid) if _alive(p)]
    assert len(workers) >= 2, workers
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    t0 = time.monotonic()
    while any(_alive(p) for p in workers) and time.monotonic() - t0 < 30:
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers), [p for p in workers if _alive(p)]
