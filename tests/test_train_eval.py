"""Tiny SB3 runs: the run folder, its logs, resume and refusal; the shaping env; evaluation."""

from __future__ import annotations

import csv
import json
import math
import shutil

import pytest
import yaml

from offline_llmrl.actions import ACTION_INDEX
from offline_llmrl.backends.rules import rank
from offline_llmrl.build import build_backend, build_env
from offline_llmrl.config import RunError, TrainConfig
from offline_llmrl.env import EnvError, make_raw_env
from offline_llmrl.evaluation import evaluate_policy, evaluate_run
from offline_llmrl.runs import ALGOS, RunFolder
from offline_llmrl.scene import STYLE_HEADWAYS, Scene
from offline_llmrl.training import train

TINY = {
    "dqn": {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500},
    "ppo": {"policy_kwargs": {"net_arch": [8]}, "n_steps": 32, "batch_size": 16, "n_epochs": 1},
}
HEADER = ["episode", "timesteps", "env_return", "shaped_return", "length", "llm_agreement",
          "llm_invalid", "lane_changes", "mean_speed", "collision", "llm_calls", "from_llm",
          "from_cache", "from_student", "from_stand_in", "from_none", "wall_s"]
METRICS = {"episodes", "mean_env_reward", "std_env_reward", "collision_rate", "mean_speed",
           "lane_changes_per_episode", "mean_time_headway", "mean_episode_length",
           "rules_agreement"}
RUNS = [(algo, backend, reward) for algo in ("dqn", "ppo")
        for backend, reward in (("none", "env"), ("rules", "combined"), ("rules", "next-best"))]
STEPS = 64


def tiny_config(algo="dqn", backend="rules", reward="combined", **kw) -> TrainConfig:
    return TrainConfig.from_dict(dict(
        algo=algo, backend=backend, reward=reward, timesteps=kw.pop("timesteps", STEPS),
        hyperparams=TINY.get(algo, {}), checkpoint_every=0, progress_bar=False, **kw))


def read_rows(path):
    with path.open() as fh:
        reader = csv.DictReader(fh)
        return reader.fieldnames, list(reader)


@pytest.fixture(scope="module", params=RUNS, ids=lambda r: "-".join(r))
def run(request, tmp_path_factory):
    """(config, folder, summary) of one tiny training run."""
    algo, backend, reward = request.param
    cfg = tiny_config(algo, backend, reward)
    if (algo, backend, reward) == ("dqn", "rules", "combined"):  # the shared run is this one
        out = request.getfixturevalue("trained_run")
        summary = json.loads((out / "summary.json").read_text())
        return cfg, out, summary
    out = tmp_path_factory.mktemp("runs") / f"{algo}-{reward}"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(out.parent / "decisions.sqlite"))
        summary = train(cfg, out, argv=["offline-llmrl", "train", "--algo", algo])
    return cfg, out, summary


@pytest.mark.slow
def test_run_folder(run):
    """Model, exact config, command line, episode log and TensorBoard events."""
    cfg, out, summary = run
    for name in ("model.zip", "config.yml", "command.txt", "episodes.csv"):
        assert (out / name).is_file(), name
    assert (out / "tb").is_dir() and any((out / "tb").rglob("events.out.tfevents*"))
    assert not (out / "checkpoints").exists()
    assert (out / "command.txt").read_text() == f"offline-llmrl train --algo {cfg.algo}\n"
    assert yaml.safe_load((out / "config.yml").read_text())["reward"]["name"] == cfg.reward.name
    folder = RunFolder(out).require()
    assert folder.load_config() == cfg
    model = ALGOS[cfg.algo].load(folder.model_file, device="cpu")
    assert model.num_timesteps == summary["timesteps"] == STEPS


@pytest.mark.slow
def test_episode_log(run):
    """One row per finished episode; the shaped return matches the reward strategy."""
    cfg, out, summary = run
    header, rows = read_rows(out / "episodes.csv")
    assert header == HEADER
    assert len(rows) >= 1 and len(rows) == summary["episodes"]
    t = 0
    for i, r in enumerate(rows, 1):
        length = int(r["length"])
        t += length
        assert int(r["episode"]) == i
        assert int(r["timesteps"]) == t
        assert r["collision"] in ("0", "1")
        env_ret, shaped = float(r["env_return"]), float(r["shaped_return"])
        agreement = float(r["llm_agreement"])
        sources = [int(r[k]) for k in ("from_llm", "from_cache", "from_student")]
        # the rules backend answers each step itself; the env reward asks nobody
        assert sources == ([0, 0, 0] if cfg.reward.name == "env" else [length, 0, 0])
        assert int(r["llm_calls"]) == sources[0]
        if cfg.reward.name == "env":
            assert shaped == env_ret
            assert math.isnan(agreement)
            continue
        assert 0.0 <= agreement <= 1.0
        if cfg.reward.name == "combined":
            assert 0.0 < shaped < length
        else:
            assert 0.0 <= shaped <= length and (2 * shaped).is_integer()
            assert shaped >= agreement * length - 1e-9
    assert t <= STEPS


@pytest.mark.parametrize(("backend", "reward"), [("rules", "combined"), ("none", "env"),
                                                  ("rules", "next-best")])
def test_build_env_step_rewards(backend, reward):
    """Stepping the training env: raw reward in info, shaped reward per strategy."""
    # highway-env trains, so the twin's raw rewards are the same floats
    cfg = tiny_config(backend=backend, reward=reward, env_config={"duration": 12},
                      sim="highway-env")
    env = build_env(cfg, build_backend(cfg))
    twin = make_raw_env(cfg.env_id, cfg.env_config)
    env.reset(seed=4)
    twin.reset(seed=4)
    for a in [3, 3, 1, 0, 4, 2, 1, 3, 0, 1, 2, 4]:
        _, r, term, trunc, info = env.step(a)
        _, raw, *_ = twin.step(a)
        assert info["env_reward"] == pytest.approx(float(raw), abs=1e-12)
        if reward == "combined":
            assert 0.0 < r < 1.0
            assert "llm_best" in info
        elif reward == "next-best":
            assert r in (0.0, 0.5, 1.0)
            assert {"llm_best", "llm_second"} <= set(info)
        else:
            assert r == info["env_reward"] and "llm_best" not in info
        if term or trunc:
            break
    env.close()
    twin.close()


def test_build_env_uses_config_weights():
    """``weights`` with c=0: the LLM answer no longer moves the combined reward."""
    cfg = tiny_config(weights={"a": 2.0, "b": 1.0, "c": 0.0}, env_config={"duration": 6})
    env = build_env(cfg, build_backend(cfg))
    env.reset(seed=2)
    for a in [3, 1, 0, 4, 1, 2]:
        _, r, term, trunc, _ = env.step(a)
        v = env.unwrapped.vehicle
        x = 2.0 * min(max((v.speed - 20.0) / 10.0, 0.0), 1.0) - float(v.crashed)
        assert r == pytest.approx(1.0 / (1.0 + math.exp(-x)), rel=1e-12)
        if term or trunc:
            break
    env.close()


@pytest.mark.slow
def test_resume_adds_timesteps(trained_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(trained_run, out)
    config_before = (out / "config.yml").read_bytes()
    _, rows_before = read_rows(out / "episodes.csv")
    cfg = RunFolder(out).load_config()
    cfg.timesteps = 32
    summary = train(cfg, out, resume=True, argv=["offline-llmrl", "train", "--resume", str(out)])
    assert summary["timesteps"] == STEPS + 32
    assert ALGOS["dqn"].load(out / "model.zip", device="cpu").num_timesteps == STEPS + 32
    _, rows = read_rows(out / "episodes.csv")
    assert rows[:len(rows_before)] == rows_before
    assert len(rows) > len(rows_before)
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    assert int(rows[-1]["timesteps"]) > STEPS
    assert (out / "command.txt").read_text().splitlines()[-1].endswith(f"--resume {out}")
    assert len((out / "command.txt").read_text().splitlines()) == 2
    assert (out / "config.yml").read_bytes() == config_before


@pytest.mark.slow
def test_refuses_non_empty_folder(trained_run, snapshot):
    """Training into an existing run without resume fails before writing anything."""
    before = snapshot(trained_run)
    with pytest.raises(RunError, match="already holds files"):
        train(tiny_config(), trained_run)
    assert snapshot(trained_run) == before


@pytest.mark.parametrize(("kw", "error", "match"), [
    ({"algo": "bogus"}, RunError, "choose one of dqn, ppo"),
    ({"backend": "bogus"}, RunError, "choose one of none, rules"),
    ({"reward": "bogus"}, RunError, "choose one of env, absolute, next-best, combined"),
    ({"timesteps": -3}, RunError, "positive"),
    ({"backend": "none", "reward": "combined"}, RunError, "needs an LLM"),
    ({"env_id": "bogus-v0"}, EnvError, "unknown env"),
])
@pytest.mark.slow
def test_bad_config_writes_nothing(tmp_path, kw, error, match):
    cfg = tiny_config(**kw)
    out = tmp_path / "new"
    with pytest.raises(error, match=match):
        train(cfg, out)
    assert not out.exists()


@pytest.mark.slow
def test_resume_needs_a_run(tmp_path):
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "notes.txt").write_text("x")
    with pytest.raises(RunError, match="not a run folder"):
        train(tiny_config(), folder, resume=True)
    assert [p.name for p in folder.iterdir()] == ["notes.txt"]


@pytest.mark.slow
def test_evaluate_metrics_and_determinism(trained_run):
    kw = dict(episodes=2, seed=11, env_config={"duration": 10})
    first = evaluate_run(trained_run, **kw)
    assert METRICS <= set(first)
    assert first == evaluate_run(trained_run, **kw)
    assert first["episodes"] == 2
    # the same two episodes played here by hand with the run's policy
    folder = RunFolder(trained_run)
    cfg = folder.load_config()
    policy = folder.policy(cfg)
    env = make_raw_env(cfg.env_id, {**cfg.env_config, "duration": 10})
    headways = STYLE_HEADWAYS.get(cfg.template.style, STYLE_HEADWAYS["default"])
    crashes, lengths, returns, agree, speeds = 0, [], [], 0, []
    for ep in range(2):
        obs, _ = env.reset(seed=11 + ep)
        done, n, total = False, 0, 0.0
        while not done:
            a = policy(obs)
            agree += a == ACTION_INDEX[rank(Scene.from_env(env), headways)[0]]
            obs, r, term, trunc, _ = env.step(a)
            speeds.append(float(env.unwrapped.vehicle.speed))
            done, n, total = term or trunc, n + 1, total + r
        crashes += env.unwrapped.vehicle.crashed
        lengths.append(n)
        returns.append(total)
    env.close()
    assert first["collision_rate"] == crashes / 2
    assert first["mean_episode_length"] == pytest.approx(sum(lengths) / 2)
    assert first["rules_agreement"] == pytest.approx(agree / sum(lengths))
    assert first["std_env_reward"] == pytest.approx(abs(returns[0] - returns[1]) / 2)
    assert first["mean_speed"] == pytest.approx(sum(speeds) / len(speeds))


@pytest.mark.slow
def test_evaluate_needs_a_run(tmp_path):
    with pytest.raises(RunError, match="not a run folder"):
        evaluate_run(tmp_path)


def _manual(env, action: int, episodes: int, seed: int):
    """A constant-action policy's returns, lengths, crashes and headways, by hand."""
    returns, lengths, crashes, headways = [], [], 0, []
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        total, n, done = 0.0, 0, False
        while not done:
            scene = Scene.from_env(env)
            if scene.current.ahead and scene.ego.speed > 0.1:
                headways.append(scene.current.ahead.distance / scene.ego.speed)
            _, r, term, trunc, _ = env.step(action)
            total, n, done = total + r, n + 1, term or trunc
        crashes += env.unwrapped.vehicle.crashed
        returns.append(total)
        lengths.append(n)
    return returns, lengths, crashes, headways


def test_evaluate_policy_against_a_manual_rollout():
    env = make_raw_env("highway-fast-v0", {"duration": 8})
    idle = ACTION_INDEX["IDLE"]
    res = evaluate_policy(lambda obs: idle, env, 2, 21)
    returns, lengths, crashes, headways = _manual(env, idle, 2, 21)
    assert res["episodes"] == 2
    assert res["mean_env_reward"] == pytest.approx(sum(returns) / 2)
    assert res["std_env_reward"] == pytest.approx(abs(returns[0] - returns[1]) / 2)
    assert res["mean_episode_length"] == pytest.approx(sum(lengths) / 2)
    assert res["collision_rate"] == crashes / 2
    assert res["lane_changes_per_episode"] == 0.0
    assert res["mean_time_headway"] == pytest.approx(sum(headways) / len(headways))
    env.close()


def test_evaluate_policy_counts_lane_changes_and_agreement():
    """One real lane change per episode counts once; following the rules agrees fully."""
    env = make_raw_env("highway-fast-v0", {"duration": 6})

    def change_once(obs):
        scene = Scene.from_env(env)
        if env.unwrapped.steps == 0:
            side = "LANE_LEFT" if "LANE_LEFT" in scene.available_actions else "LANE_RIGHT"
            return ACTION_INDEX[side]
        return ACTION_INDEX["IDLE"]

    assert evaluate_policy(change_once, env, 2, 3)["lane_changes_per_episode"] == 1.0
    follow = evaluate_policy(lambda obs: ACTION_INDEX[rank(Scene.from_env(env))[0]], env, 1, 3)
    assert follow["rules_agreement"] == 1.0
    env.close()


def test_evaluate_policy_ignores_impossible_lane_changes():
    """On a one-lane road the ego cannot change lane, however often it asks to."""
    env = make_raw_env("highway-fast-v0", {"lanes_count": 1, "duration": 5})
    res = evaluate_policy(lambda obs: ACTION_INDEX["LANE_LEFT"], env, 1, 0)
    assert env.unwrapped.vehicle.lane_index[2] == 0
    env.close()
    assert res["lane_changes_per_episode"] == 0.0


def test_episode_log_ignores_impossible_lane_changes():
    """The ``lane_changes`` column of episodes.csv, on a one-lane road."""
    cfg = tiny_config(env_config={"lanes_count": 1, "duration": 5}, sim="highway-env")
    env = build_env(cfg, build_backend(cfg))
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(ACTION_INDEX["LANE_LEFT"])
        done = term or trunc
    assert env.unwrapped.vehicle.lane_index[2] == 0
    env.close()
    assert info["episode_stats"]["lane_changes"] == 0


def test_agreement_is_with_the_rules_driver_of_the_runs_style():
    """``rules_agreement`` scores against the style's headways, not the default driver's."""
    env = make_raw_env("highway-fast-v0", {"duration": 8})
    cautious = STYLE_HEADWAYS["conservative"]
    follow = lambda obs: ACTION_INDEX[rank(Scene.from_env(env), cautious)[0]]  # noqa: E731
    assert evaluate_policy(follow, env, 2, 5, cautious)["rules_agreement"] == 1.0
    default = evaluate_policy(follow, env, 2, 5)["rules_agreement"]
    env.close()
    assert default < 1.0
