"""``--sim envpool``: EnvPool's C++ port of highway-env trains, highway-env evaluates."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from offline_llmrl.actions import ACTION_INDEX
from offline_llmrl.build import BatchedVecEnv, build_backend, build_env
from offline_llmrl.config import TrainConfig
from offline_llmrl.env import make_raw_env
from offline_llmrl.fastsim import (
    NOT_READ,
    SCENE_VEHICLES,
    EnvPoolBatch,
    SimError,
    envpool_available,
    envpool_settings,
)
from offline_llmrl.models import default_model_path
from offline_llmrl.scene import Scene
from offline_llmrl.training import train

pytestmark = pytest.mark.skipif(not envpool_available(),
                                reason="EnvPool not installed (pip install '.[envpool]')")

CLI = [sys.executable, "-m", "offline_llmrl.cli"]
DQN_TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500}
PPO_TINY = {"policy_kwargs": {"net_arch": [8]}, "n_steps": 16, "batch_size": 32, "n_epochs": 1}


def _cfg(steps: int = 64, n_envs: int = 1, algo: str = "dqn", reward: str = "combined",
         backend: str = "rules", **llm) -> TrainConfig:
    return TrainConfig.from_dict({
        "algo": algo, "timesteps": steps, "n_envs": n_envs, "checkpoint_every": 0,
        "progress_bar": False, "sim": "envpool", "env_config": {"duration": 8},
        "hyperparams": DQN_TINY if algo == "dqn" else PPO_TINY,
        "reward": {"name": reward}, "llm": {"backend": backend, **llm}})


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "episodes.csv").open() as fh:
        return list(csv.DictReader(fh))


def _cli(args: list[str], cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "OFFLINE_LLMRL_CACHE": str(cwd / "decisions.sqlite")}
    return subprocess.run(CLI + args, env=env, capture_output=True, text=True, timeout=timeout,
                          cwd=cwd)


def test_the_agent_sees_highway_envs_observation_and_the_scene_reads_more_rows():
    env = make_raw_env("highway-fast-v0", sim="envpool", seed=3)
    obs, info = env.reset(seed=3)
    assert obs.shape == (5, 5) == env.observation_space.shape
    k = env.unwrapped.kinematics()
    assert k["obs"].shape == (SCENE_VEHICLES, 5)
    np.testing.assert_array_equal(k["obs"][:5], obs)  # the agent's rows are the scene's first
    scene = Scene.from_env(env)
    assert scene.ego.speed == pytest.approx(info["speed"]) == env.unwrapped.vehicle.speed
    assert len(scene.lanes) == 3 and all(lv.behind_seen == 10.0 for lv in scene.lanes)
    assert "IDLE" in scene.available_actions
    # a reset with the same seed is the same episode; another seed another
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(again, obs)
    other, _ = env.reset(seed=4)
    assert not np.array_equal(other, obs)
    env.close()


def test_faster_and_slower_move_the_available_actions_as_in_highway_env():
    env = make_raw_env("highway-fast-v0", {"lanes_count": 4}, sim="envpool", seed=0)
    env.reset(seed=0)
    u = env.unwrapped
    for _ in range(3):
        env.step(ACTION_INDEX["FASTER"])
    assert "FASTER" not in Scene.from_env(env).available_actions  # at the top target speed
    assert Scene.from_env(env).extra["target_speed"] == 30.0
    for _ in range(4):
        _, _, term, _, _ = env.step(ACTION_INDEX["SLOWER"])
        if term:
            break
    if not u.vehicle.crashed:
        assert "SLOWER" not in Scene.from_env(env).available_actions
    env.close()


def test_one_batched_step_is_each_env_stepped_alone():
    """n envs in one EnvPool call give what n pools of one, seeded seed + i, give."""
    n, seed = 3, 11
    batch = EnvPoolBatch("highway-fast-v0", {}, n, seed)
    slots = [batch.slot(i) for i in range(n)]
    alone = [make_raw_env("highway-fast-v0", sim="envpool", seed=seed + i) for i in range(n)]
    for s, a, i in zip(slots, alone, range(n), strict=True):
        np.testing.assert_array_equal(s.reset(seed=seed + i)[0], a.reset(seed=seed + i)[0])
    rng = np.random.default_rng(0)
    for _ in range(40):
        actions = rng.integers(0, 5, n)
        batch.step_all(actions)
        for s, a, act in zip(slots, alone, actions, strict=True):
            got, want = s.step(int(act)), a.step(int(act))
            np.testing.assert_array_equal(got[0], want[0])
            assert got[1:4] == want[1:4]
            if got[2] or got[3]:
                s.reset(), a.reset()
    batch.close()
    for a in alone:
        a.close()


@pytest.mark.parametrize("algo", ["dqn", "ppo"])
@pytest.mark.slow
def test_n_envs_are_one_envpool_batch_with_their_own_episodes(tmp_path, algo):
    n = 8 if algo == "ppo" else 2
    cfg = _cfg(steps=256, n_envs=n, algo=algo)
    env = build_env(cfg, build_backend(cfg))
    assert isinstance(env, BatchedVecEnv) and env.batch.n == n
    env.close()
    summary = train(cfg, tmp_path / "run")
    assert summary["timesteps"] == 256 and summary["sim"] == "envpool"
    rows = _rows(tmp_path / "run")
    # every env's episodes (duration 8) are rows of their own, each step decided
    assert len(rows) >= 256 // 8 - n
    answered = [sum(int(r[f"from_{s}"]) for s in ("llm", "cache", "student", "stand_in", "none"))
                for r in rows]
    assert answered == [int(r["length"]) for r in rows]
    assert all(1 <= int(r["length"]) <= 8 for r in rows)
    assert sum(int(r["length"]) for r in rows) <= 256


@pytest.mark.parametrize("reward", ["env", "absolute", "next-best", "combined", "proxy"])
@pytest.mark.slow
def test_every_reward_trains_on_envpool(tmp_path, reward):
    backend = "none" if reward == "env" else "rules"
    summary = train(_cfg(steps=96, reward=reward, backend=backend), tmp_path / "run")
    assert summary["timesteps"] == 96
    rows = _rows(tmp_path / "run")
    assert rows and all(1 <= int(r["length"]) <= 8 for r in rows)
    cfg = yaml.safe_load((tmp_path / "run" / "config.yml").read_text())
    assert cfg["sim"] == "envpool" and cfg["eval_sim"] == "highway-env"


@pytest.mark.llama
@pytest.mark.slow
def test_the_bundled_model_amortized_on_envpool(tmp_path):
    if not default_model_path().exists():
        pytest.skip("bundled model not fetched")
    summary = train(_cfg(steps=200, backend="llama", prompt="adapter-default", budget=0.05),
                    tmp_path / "run")
    st = summary["reward_student"]
    assert st["steps"] == 200
    assert 0 < st["llm_calls"] <= 0.05 * 200 + 1


@pytest.mark.slow
def test_trained_on_envpool_evaluated_on_highway_env(tmp_path):
    run = tmp_path / "run"
    res = _cli(["train", "--sim", "envpool", "--backend", "rules", "--timesteps", "300",
                "--no-progress", "--out", str(run), "--env-config", str(_dur(tmp_path))], tmp_path)
    assert res.returncode == 0, res.stderr
    ev = _cli(["evaluate", str(run), "--episodes", "2", "--json"], tmp_path)
    assert ev.returncode == 0, ev.stderr
    highway = json.loads(ev.stdout)
    cfg = yaml.safe_load((run / "config.yml").read_text())
    cfg["eval_sim"] = "envpool"
    (run / "config.yml").write_text(yaml.safe_dump(cfg))
    pooled = json.loads(_cli(["evaluate", str(run), "--episodes", "2", "--json"],
                             tmp_path).stdout)
    # the same policy on the other simulator: other episodes
    assert [e["seed"] for e in highway["per_episode"]] == [10000, 10001]
    assert highway["per_episode"] != pooled["per_episode"]


def _dur(tmp_path: Path) -> Path:
    path = tmp_path / "env.yml"
    path.write_text("duration: 8\n")
    return path


@pytest.mark.slow
def test_a_killed_envpool_run_resumes_from_its_checkpoint(tmp_path):
    run = tmp_path / "run"
    hp = tmp_path / "hp.yml"
    hp.write_text(yaml.safe_dump({**DQN_TINY, "buffer_size": 5000}))
    proc = subprocess.Popen(
        CLI + ["train", "--sim", "envpool", "--backend", "rules", "--timesteps", "1000000",
               "--checkpoint-every", "200", "--hyperparams", str(hp), "--no-progress",
               "--out", str(run)], cwd=tmp_path, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
        env={**os.environ, "OFFLINE_LLMRL_CACHE": str(tmp_path / "d.sqlite")})
    t0 = time.monotonic()
    # the zip is written last (atomically), so its presence marks the checkpoint complete
    while not (run / "checkpoints" / "model_600_steps.zip").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 240
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    res = _cli(["train", "--resume", str(run), "--timesteps", "50", "--no-progress"], tmp_path)
    assert res.returncode == 0, res.stderr
    steps = int(res.stderr.split("resuming from the checkpoint at step ")[1].split()[0])
    assert steps >= 600
    summary = json.loads((run / "summary.json").read_text())
    assert summary["timesteps"] == steps + 50 and summary["sim"] == "envpool"


@pytest.mark.parametrize(("config", "needle"), [
    ({"other_vehicles_type": "highway_env.vehicle.behavior.AggressiveVehicle"},
     "EnvPool's highway-fast-v0 has no setting 'other_vehicles_type'"),
    ({"observation": {"type": "OccupancyGrid"}}, "observation.type='Kinematics' only"),
    ({"observation": {"type": "Kinematics", "absolute": True}}, "observation.absolute=False"),
])
@pytest.mark.slow
def test_a_setting_envpool_lacks_is_one_line_and_no_run_folder(tmp_path, config, needle):
    path = tmp_path / "env.yml"
    path.write_text(yaml.safe_dump(config))
    run = tmp_path / "run"
    res = _cli(["train", "--sim", "envpool", "--env-config", str(path), "--out", str(run)], tmp_path)
    assert res.returncode == 2
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not run.exists()


@pytest.mark.parametrize("env_id", ["exit-v0", "roundabout-v0", "intersection-v0",
                                    "two-way-v0"])
def test_envpools_fixed_ports_start_every_episode_from_one_scene(env_id):
    """Why exit-v0, roundabout-v0, intersection-v0 and two-way-v0 are refused whatever their
    observation holds: EnvPool's port draws nothing at reset, so envs of different seeds, and
    each env's next episode, start from the same scene and, under the same actions, stay in
    it (highway-env's draws its traffic). Were that to change, the reading could be built."""
    import envpool

    assert "one fixed scene" in NOT_READ[env_id]
    # the intersection acts with 3 actions (0: slower, 1: idle, 2: faster)
    actions = ((2, 1, 0) if env_id.startswith("intersection") else
               (ACTION_INDEX["FASTER"], ACTION_INDEX["LANE_RIGHT"], ACTION_INDEX["IDLE"]))
    def states(env) -> np.ndarray:
        """Every vehicle's absolute place and speed in each env (EnvPool's debug states: the
        two-way port's time-to-collision grid barely moves in a few steps)."""
        return np.array([[(v.x, v.y, v.speed) for v in d.vehicles] for d in env.debug_states()])

    runs = []
    for seed in (0, 1, 12345):
        env = envpool.make(env_id, env_type="gymnasium", num_envs=2, seed=seed)
        env.reset()
        frames = [states(env)]
        for a in actions * 3:
            env.step(np.array([a, a]))
            frames.append(states(env))
        env.reset()  # the next episode
        frames.append(states(env))
        env.close()
        runs.append(np.stack(frames))
    assert all(np.array_equal(run[:, 0], run[:, 1]) for run in runs)  # envs of one pool
    assert all(np.array_equal(runs[0], run) for run in runs[1:])  # pools of other seeds
    assert np.array_equal(runs[0][0], runs[0][-1])  # the next episode starts as the first
    # and the scene moves: a real episode (two-way's may end and start again within these)
    assert any(not np.array_equal(runs[0][0], f) for f in runs[0][1:-1])
    # highway-fast-v0's port draws its traffic: seeds give other scenes
    a, b = (envpool.make("highway-fast-v0", env_type="gymnasium", num_envs=1, seed=s).reset()[0]
            for s in (0, 1))
    assert not np.array_equal(a, b)


@pytest.mark.slow
def test_an_env_envpool_does_not_read_is_one_line(tmp_path):
    res = _cli(["train", "--sim", "envpool", "--env", "merge-v0", "--out", "run"], tmp_path)
    assert res.returncode == 2 and "--sim highway-env" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()
    with pytest.raises(SimError, match="one controlled vehicle"):
        envpool_settings("highway-fast-v0", {"controlled_vehicles": 2})


# what each port EnvPool does not read observes, as NOT_READ says: (shape of one env's
# observation, whether the ego's normalized x stays within [-1, 1] as it drives)
OBSERVES = {"merge-v0": ((5, 5), True), "roundabout-v0": ((5, 5), True),
            "exit-v0": ((15, 7), False), "intersection-v0": ((15, 7), True),
            "two-way-v0": ((3, 3, 5), None), "u-turn-v0": ((3, 3, 16), None)}


@pytest.mark.parametrize("env_id", sorted(OBSERVES))
def test_each_port_envpool_does_not_read_is_refused_with_what_it_observes(env_id):
    """The reason in each refusal holds for EnvPool itself: the observation's shape (a 5- or
    15-row Kinematics table, or a time-to-collision grid), and whether the ego's x is clipped
    (merge: it reaches 1.0, 200 m, before the ramp ends) or not (exit: highway-env's
    ExitObservation places it relative to the exit; exit-v0 is refused for its fixed reset,
    tested below)."""
    import envpool

    with pytest.raises(SimError, match="not " + env_id) as err:
        envpool_settings(env_id, {})
    assert NOT_READ[env_id] in str(err.value) and "--sim highway-env" in str(err.value)
    shape, clipped = OBSERVES[env_id]
    env = envpool.make(env_id, env_type="gymnasium", num_envs=1, seed=0)
    obs, _ = env.reset()
    assert obs.shape[1:] == shape
    if clipped is not None:
        faster = 2 if env_id.startswith("intersection") else ACTION_INDEX["FASTER"]
        xs = [float(obs[0, 0, 1])]
        for _ in range(30):
            obs, _, term, trunc, _ = env.step(np.array([faster]))
            xs.append(float(obs[0, 0, 1]))
            if term[0] or trunc[0]:
                break
        assert (max(abs(x) for x in xs) <= 1.0) is clipped, xs
        if env_id == "merge-v0":
            assert max(xs) == 1.0, xs  # 200 m and on: clipped, the merge zone not in view
    env.close()


@pytest.mark.slow
def test_an_unknown_sim_is_one_line(tmp_path):
    res = _cli(["train", "--sim", "carla", "--out", "run"], tmp_path)
    assert res.returncode == 2 and "unknown --sim 'carla'" in res.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_without_envpool_the_sim_names_the_extra(tmp_path):
    code = ("import sys; sys.modules['envpool'] = None\n"
            "from offline_llmrl.cli import main\n"
            "sys.argv = ['offline-llmrl', 'train', '--sim', 'envpool', '--out', 'run']\n"
            "main()")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=120)
    assert res.returncode == 2
    assert "pip install 'offline-llmrl[envpool]'" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


@pytest.mark.slow
def test_make_env_on_envpool_is_the_shaped_env_train_uses():
    import offline_llmrl

    env = offline_llmrl.make_env("highway-fast-v0", backend="rules", reward="combined",
                                 sim="envpool", seed=5)
    assert env.unwrapped.sim == "envpool"
    obs, _ = env.reset(seed=5)
    assert obs.shape == (5, 5)
    _, shaped, _, _, info = env.step(1)
    assert info["llm_source"] == "llm" and info["shaped_reward"] == shaped
    assert info["llm_best"] in ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")
    env.close()


def test_a_run_that_names_no_sim_trains_on_envpool_where_it_ports_the_env():
    """The training default: EnvPool for the straight highway it ports (its agents drive no
    worse on highway-env's evaluation: experiments/sim.yml), highway-env for every other env
    and wherever EnvPool is not installed; evaluation stays on highway-env."""
    for data, sim in (({}, "envpool"), ({"env_id": "highway-v0"}, "envpool"),
                      ({"env_id": "merge-v0"}, "highway-env"),
                      ({"sim": "highway-env"}, "highway-env")):
        cfg = TrainConfig.from_dict(data)
        assert (cfg.sim, cfg.eval_sim) == (sim, "highway-env"), data
        assert cfg.to_dict()["sim"] == sim  # config.yml records what it resolved to
    code = ("import sys; sys.modules['envpool'] = None\n"
            "from offline_llmrl.config import TrainConfig\n"
            "print(TrainConfig().sim)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "highway-env", res.stderr
