"""Bad ``--config`` and ``--hyperparams`` values, each refused by ``offline-llmrl train`` on both
simulators in one line, exit 2, before the run folder exists; good ones still pass, and what
they set is what the env and SB3 are made with."""

from __future__ import annotations

import math
import sys

import pytest
import yaml

from offline_llmrl.cli import main
from offline_llmrl.config import TrainConfig
from offline_llmrl.env import default_config, env_ids, make_raw_env
from offline_llmrl.env_settings import EnvError, check_settings
from offline_llmrl.fastsim import PORTED, SimError, envpool_available
from offline_llmrl.scene import Scene

SIMS = ["highway-env", pytest.param("envpool", marks=pytest.mark.skipif(
    not envpool_available(), reason="EnvPool is not installed"))]

# (what the one error line must name, the --config file's content)
BAD_CONFIGS = [
    # wrong types
    ("lanes_count", {"lanes_count": "four"}),
    ("duration", {"duration": [10]}),
    ("vehicles_count", {"vehicles_count": True}),
    ("policy_frequency", {"policy_frequency": None}),
    ("simulation_frequency", {"simulation_frequency": "15"}),
    ("reward_speed_range", {"reward_speed_range": "fast"}),
    ("normalize_reward", {"normalize_reward": "yes"}),
    ("observation", {"observation": "Kinematics"}),
    ("action", {"action": "DiscreteMetaAction"}),
    ("initial_lane_id", {"initial_lane_id": [0]}),
    ("centering_position", {"centering_position": ["a", "b"]}),
    ("observation.absolute", {"observation": {"type": "Kinematics", "absolute": "yes"}}),
    ("action.target_speeds", {"action": {"type": "DiscreteMetaAction", "target_speeds": "fast"}}),
    # negatives
    ("vehicles_count", {"vehicles_count": -5}),
    ("duration", {"duration": -1}),
    ("initial_lane_id", {"initial_lane_id": -1}),
    ("collision_reward", {"collision_reward": -1000}),
    ("observation.vehicles_count", {"observation": {"type": "Kinematics", "vehicles_count": -3}}),
    # zero
    ("lanes_count", {"lanes_count": 0}),
    ("policy_frequency", {"policy_frequency": 0}),
    ("simulation_frequency", {"simulation_frequency": 0}),
    ("duration", {"duration": 0}),
    ("ego_spacing", {"ego_spacing": 0}),
    ("vehicles_density", {"vehicles_density": 0}),
    ("observation.vehicles_count", {"observation": {"type": "Kinematics", "vehicles_count": 0}}),
    ("observation.features", {"observation": {"type": "Kinematics", "features": []}}),
    # relations between keys
    ("policy_frequency=10 is above simulation_frequency=5", {"policy_frequency": 10}),
    ("policy_frequency=4 is above simulation_frequency=3",
     {"simulation_frequency": 3, "policy_frequency": 4}),
    ("reward_speed_range", {"reward_speed_range": [30, 20]}),
    ("reward_speed_range", {"reward_speed_range": [20, 20]}),
    ("collision_reward", {"collision_reward": 0.5}),  # = high_speed + right_lane: nan rewards
    ("high_speed_reward", {"high_speed_reward": -2, "right_lane_reward": 0}),  # upside down
    ("action.target_speeds",
     {"action": {"type": "DiscreteMetaAction", "target_speeds": [30, 20, 25]}}),
    ("longitudinal and lateral are both false",
     {"action": {"type": "DiscreteMetaAction", "longitudinal": False, "lateral": False}}),
    # lane ids out of range
    ("initial_lane_id=3 is past the last lane", {"initial_lane_id": 3}),
    ("initial_lane_id=2 is past the last lane", {"lanes_count": 2, "initial_lane_id": 2}),
    ("initial_lane_id=1 is past the last lane", {"lanes_count": 1, "initial_lane_id": 1}),
    ("initial_lane_id", {"initial_lane_id": 1.5}),
    ("initial_lane_id", {"initial_lane_id": 12}),
    # strings naming a type that does not exist
    ("observation.type", {"observation": {"type": "Bogus"}}),
    ("observation.type", {"observation": {"type": "MultiAgentObservation"}}),
    ("observation.type", {"observation": {"type": ["Kinematics"]}}),
    ("action.type", {"action": {"type": "Bogus"}}),
    ("action.type", {"action": {"type": "ContinuousAction"}}),
    ("other_vehicles_type", {"other_vehicles_type": "bogus.Vehicle"}),
    ("other_vehicles_type", {"other_vehicles_type": "os.path"}),
    ("observation.order", {"observation": {"type": "Kinematics", "order": "random"}}),
    ("observation.features", {"observation": {"type": "Kinematics", "features": ["speed"]}}),
    # huge observation sizes (each would allocate gigabytes, or hang)
    ("observation.vehicles_count",
     {"observation": {"type": "Kinematics", "vehicles_count": 10**9}}),
    ("vehicles_count", {"vehicles_count": 10**9}),
    ("observation.horizon", {"observation": {"type": "TimeToCollision", "horizon": 10**6}}),
    ("observation.cells", {"observation": {"type": "LidarObservation", "cells": 10**8}}),
    ("observation.grid_size", {"observation": {
        "type": "OccupancyGrid", "grid_size": [[-1e6, 1e6], [-1e6, 1e6]], "grid_step": [0.1, 0.1]}}),
    ("observation.observation_shape", {"observation": {
        "type": "GrayscaleObservation", "observation_shape": [100000, 100000], "stack_size": 4,
        "weights": [0.3, 0.6, 0.1]}}),
    # nested garbage, non-finite numbers, typos
    ("duration", {"duration": {"a": [1, {"b": None}]}}),
    ("duration", {"duration": math.nan}),
    ("vehicles_density", {"vehicles_density": math.inf}),
    ("observation.features_range",
     {"observation": {"type": "Kinematics", "features_range": {"x": "wide"}}}),
    ("observation.vehicles_count", {"observation": {"type": "Kinematics", "vehicles_count": {"n": 5}}}),
    ("observation needs a type", {"observation": {}}),
    ("observation.grid_step", {"observation": {"type": "OccupancyGrid", "grid_step": [0, 0]}}),
    ("GrayscaleObservation needs", {"observation": {"type": "GrayscaleObservation"}}),
    ("did you mean 'lanes_count'", {"lane_count": 5}),
    ("did you mean 'vehicles_count'", {"observation": {"type": "Kinematics", "vehicle_count": 7}}),
    ("action has no setting 'bogus'", {"action": {"type": "DiscreteMetaAction", "bogus": 1}}),
    ("has no config key 1", {1: 2}),
]
BAD_YAML = [("expected a mapping", "- 1\n- 2\n"), ("not valid YAML", "duration: [1\n")]

# (what the one error line must name, the --hyperparams file's content, extra arguments)
DQN, PPO = ["--algo", "dqn"], ["--algo", "ppo"]
BAD_HYPERPARAMS = [
    ("learning_rate=-1", {"learning_rate": -1}, DQN),
    ("learning_rate='fast'", {"learning_rate": "fast"}, DQN),
    ("batch_size=0", {"batch_size": 0}, DQN),
    ("batch_size='x32'", {"batch_size": "x32"}, PPO),
    ("buffer_size='big'", {"buffer_size": "big"}, DQN),
    ("gamma=[0.9]", {"gamma": [0.9]}, DQN),
    ("gamma=1.5", {"gamma": 1.5}, PPO),
    ("tau=0", {"tau": 0}, DQN),
    ("learning_starts=-1", {"learning_starts": -1}, DQN),
    ("target_update_interval=0", {"target_update_interval": 0}, DQN),
    ("exploration_fraction=2", {"exploration_fraction": 2}, DQN),
    ("train_freq", {"train_freq": [1, "steps"]}, DQN),
    ("n_epochs=0", {"n_epochs": 0}, PPO),
    ("clip_range=0", {"clip_range": 0}, PPO),
    ("gae_lambda=1.5", {"gae_lambda": 1.5}, PPO),
    ("device='tpu'", {"device": "tpu"}, DQN),
    ("policy_kwargs", {"policy_kwargs": "big"}, DQN),
    ("policy_kwargs.net_arch", {"policy_kwargs": {"net_arch": {"pi": "x"}}}, PPO),
    ("policy_kwargs.net_arch", {"policy_kwargs": {"net_arch": {"pi": [8], "vf": "x"}}}, PPO),
    ("policy_kwargs.net_arch", {"policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}}}, DQN),
    ("policy_kwargs.net_arch", {"policy_kwargs": {"net_arch": [0]}}, DQN),
    ("policy_kwargs.ortho_init", {"policy_kwargs": {"ortho_init": False}}, DQN),
    ("policy_kwargs.ortho_init", {"policy_kwargs": {"ortho_init": "no"}}, PPO),
    ("policy_kwargs.optimizer_kwargs.lr", {"policy_kwargs": {"optimizer_kwargs": {"lr": 1}}}, DQN),
    ("policy_kwargs.optimizer_kwargs.bogus",
     {"policy_kwargs": {"optimizer_kwargs": {"bogus": 1}}}, DQN),
    ("policy_kwargs.optimizer_kwargs.betas",
     {"policy_kwargs": {"optimizer_kwargs": {"betas": [0.9, 1.5]}}}, PPO),
    ("replay_buffer_kwargs.x", {"replay_buffer_kwargs": {"x": 1}}, DQN),
    ("rollout_buffer_kwargs.gamma", {"rollout_buffer_kwargs": {"gamma": 0.9}}, PPO),
    ("handle_timeout_termination: false", {"optimize_memory_usage": True}, DQN),
    ("batch_size=1 is not allowed for PPO", {"batch_size": 1}, PPO),
    ("n_steps=1 with 1 env", {"n_steps": 1}, PPO),
    ("replay_buffer_class is chosen by the run", {"replay_buffer_class": "x"}, DQN),
    ("DQN takes no 'learning_rat'", {"learning_rat": 0.1}, DQN),
    ("PPO takes no 'buffer_size'", {"buffer_size": 100}, PPO),
    ("learning_starts=100 is not below --timesteps 50", {"learning_starts": 100}, DQN),
    ("expected a mapping", [1, 2], DQN),
]


def _config_flag() -> str:
    """The train command's option for highway-env settings (``--env-config``, once ``--config``)."""
    from offline_llmrl.cli.options import ConfigOpt

    return "--env-config" if "--env-config" in ConfigOpt.param_decls else "--config"


def _train(tmp_path, monkeypatch, capsys, flag: str, text: str, sim: str,
           extra: list[str] = ()) -> tuple[int, str]:
    """``offline-llmrl train`` in this process with ``text`` as the ``flag`` file."""
    f = tmp_path / "in.yml"
    f.write_text(text)
    monkeypatch.setattr(sys, "argv", [
        "offline-llmrl", "train", "--backend", "rules", "--timesteps", "50", "--sim", sim,
        *extra, flag, str(f), "--out", str(tmp_path / "run"), "--no-progress"])
    with pytest.raises(SystemExit) as exit_:
        main()  # anything but an OfflineLLMRLError escapes here, and fails the test
    return exit_.value.code, capsys.readouterr().err


def _one_line(code: int, err: str, needle: str, tmp_path) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert needle in lines[0], err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize(("needle", "config"), BAD_CONFIGS, ids=[str(c) for _, c in BAD_CONFIGS])
def test_a_bad_config_value_is_one_line_exit_2_and_no_run_folder(tmp_path, monkeypatch, capsys,
                                                                  sim, needle, config):
    code, err = _train(tmp_path, monkeypatch, capsys, _config_flag(), yaml.safe_dump(config), sim)
    _one_line(code, err, needle, tmp_path)


@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize(("needle", "text"), BAD_YAML)
def test_a_config_file_that_is_not_a_mapping_is_one_line(tmp_path, monkeypatch, capsys, sim,
                                                          needle, text):
    _one_line(*_train(tmp_path, monkeypatch, capsys, _config_flag(), text, sim), needle, tmp_path)


@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize(("needle", "hp", "extra"), BAD_HYPERPARAMS,
                         ids=[f"{e[1]}-{h}" for _, h, e in BAD_HYPERPARAMS])
def test_a_bad_hyperparameter_is_one_line_exit_2_and_no_run_folder(tmp_path, monkeypatch, capsys,
                                                                   sim, needle, hp, extra):
    code, err = _train(tmp_path, monkeypatch, capsys, "--hyperparams", yaml.safe_dump(hp), sim,
                       extra)
    _one_line(code, err, needle, tmp_path)


def test_every_offered_envs_own_settings_pass_the_check():
    """Each env's own default config, given back as a --config, is accepted on highway-env
    (and on EnvPool for its ports): the rules hold highway-env's own values."""
    for env_id in env_ids():
        assert check_settings(env_id, default_config(env_id)) == default_config(env_id)
    if envpool_available():
        for env_id in PORTED:
            own = {k: v for k, v in default_config(env_id).items() if k in (
                "lanes_count", "vehicles_count", "duration", "simulation_frequency",
                "policy_frequency", "initial_lane_id", "reward_speed_range", "ego_spacing")}
            check_settings(env_id, own, "envpool")


GOOD_CONFIGS = [
    {},
    {"duration": 8, "lanes_count": 2, "initial_lane_id": 1, "vehicles_count": 10},
    {"simulation_frequency": 10, "policy_frequency": 5, "duration": 4},
    {"observation": {"type": "Kinematics", "vehicles_count": 7}, "duration": 4},
    {"reward_speed_range": [15, 35], "initial_lane_id": None, "collision_reward": -2},
]


@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize("config", GOOD_CONFIGS, ids=[str(c) for c in GOOD_CONFIGS])
def test_good_config_values_pass_and_are_what_the_env_is_made_with(sim, config):
    cfg = TrainConfig.from_dict({"env_config": config, "sim": sim, "timesteps": 50,
                                 "progress_bar": False})
    cfg.validate()
    env = make_raw_env(cfg.env_id, config, sim=sim, seed=0)
    try:
        obs, _ = env.reset(seed=0)
        rows = config.get("observation", {}).get("vehicles_count", 5)
        assert obs.shape == (rows, 5)
        settings = env.unwrapped.config if sim == "highway-env" else env.config
        for key in ("lanes_count", "policy_frequency", "simulation_frequency"):
            if key in config:
                assert settings[key] == config[key]
        if config.get("initial_lane_id") is not None:  # the ego starts in the lane asked for
            assert Scene.from_env(env).ego.lane == config["initial_lane_id"]
    finally:
        env.close()


def test_highway_env_only_values_pass_there_and_envpool_names_them():
    """Settings highway-env takes that EnvPool's port does not: accepted for --sim highway-env
    (the observation and actions they ask for are what the env gives), and on EnvPool refused
    naming the setting."""
    config = {"observation": {"type": "OccupancyGrid", "grid_step": [5, 5]},
              "action": {"type": "DiscreteMetaAction", "target_speeds": [10, 20, 30, 35]},
              "other_vehicles_type": "highway_env.vehicle.behavior.AggressiveVehicle",
              "duration": 4}
    env = make_raw_env("highway-fast-v0", config)
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == (4, 11, 11)  # presence, vx, vy, on_road over 55 m / 5 m
        assert list(env.unwrapped.action_type.target_speeds) == [10, 20, 30, 35]
    finally:
        env.close()
    if envpool_available():
        with pytest.raises(SimError, match="EnvPool's highway-fast-v0"):
            check_settings("highway-fast-v0", config, "envpool")


def test_what_the_simulator_still_refuses_is_one_line_naming_the_key(monkeypatch):
    """A value the rules let through that highway-env fails on when the env is made: one
    EnvError naming the key that fails on its own, not the simulator's traceback."""
    import gymnasium as gym

    real = gym.make

    def make(env_id, config=None, **kw):
        if (config or {}).get("vehicles_density") == 3.0:
            raise ZeroDivisionError("float division by zero")
        return real(env_id, config=config, **kw)

    monkeypatch.setattr(gym, "make", make)
    with pytest.raises(EnvError, match=r"vehicles_density=3\.0: highway-env cannot make the env "
                       r"with it \(ZeroDivisionError: float division by zero\); change "
                       r"vehicles_density or leave it out") as e:
        make_raw_env("highway-fast-v0", {"duration": 4, "vehicles_density": 3.0})
    assert "\n" not in str(e.value)


GOOD_HYPERPARAMS = [
    ("dqn", {"learning_rate": "5e-4", "batch_size": 16, "buffer_size": "1e3",
             "policy_kwargs": {"net_arch": [8], "optimizer_kwargs": {"eps": 1e-5}},
             "optimize_memory_usage": True,
             "replay_buffer_kwargs": {"handle_timeout_termination": False}}),
    ("dqn", {"train_freq": [1, "episode"], "learning_starts": 10, "policy_kwargs": {"net_arch": [8]}}),
    ("ppo", {"n_steps": 8, "batch_size": 4, "policy_kwargs": {
        "net_arch": {"pi": [8], "vf": [8]}, "ortho_init": False,
        "optimizer_kwargs": {"betas": [0.9, 0.99]}}}),
    ("ppo", {"n_steps": 1, "batch_size": 1, "normalize_advantage": False,
             "policy_kwargs": {"net_arch": [8]}}),
]


@pytest.mark.parametrize(("algo", "hp"), GOOD_HYPERPARAMS, ids=[str(h) for _, h in GOOD_HYPERPARAMS])
def test_good_hyperparameters_pass_and_sb3_builds_them(algo, hp):
    from offline_llmrl.training import hyperparams

    cfg = TrainConfig.from_dict({"algo": algo, "hyperparams": hp, "timesteps": 50,
                                 "sim": "highway-env", "progress_bar": False,
                                 "env_config": {"duration": 4}})
    cfg.validate()
    resolved = hyperparams(algo, cfg.env_id, cfg.hyperparams)
    from offline_llmrl.runs import ALGOS

    env = make_raw_env(cfg.env_id, cfg.env_config)
    try:
        model = ALGOS[algo](env=env, seed=0, verbose=0, **resolved)
        assert model.learning_rate == resolved["learning_rate"]
        assert model.batch_size == resolved["batch_size"]
    finally:
        env.close()


@pytest.mark.skipif(not envpool_available(), reason="EnvPool is not installed")
def test_what_envpool_still_refuses_is_one_line_naming_the_key(monkeypatch):
    import envpool

    real = envpool.make_spec

    def make_spec(env_id, **kw):
        if kw.get("ego_spacing") == 3.0:
            raise ValueError("ego_spacing out of range")
        return real(env_id, **kw)

    monkeypatch.setattr(envpool, "make_spec", make_spec)
    with pytest.raises(SimError, match=r"EnvPool's highway-fast-v0 refuses ego_spacing=3\.0 "
                       r"\(ego_spacing out of range\); change ego_spacing or leave it out, or "
                       r"train with --sim highway-env"):
        make_raw_env("highway-fast-v0", {"duration": 4, "ego_spacing": 3.0}, sim="envpool")
