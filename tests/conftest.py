"""Shared fixtures: an isolated decision cache, hand-built scenes, real env scenes, a tiny run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from offline_llmrl.env import make_raw_env
from offline_llmrl.scene import DEFAULT_HEADWAYS, Ego, Headways, LaneView, Neighbour, Scene, assess

DQN_TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500}
MIN_SPEED, MAX_SPEED = 20.0, 30.0  # highway-env's default target speeds for the ego


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    """No test writes the decision cache in the home folder."""
    monkeypatch.setenv("OFFLINE_LLMRL_CACHE", str(tmp_path / "decisions.sqlite"))


def build_scene(ego_lane: int = 0, speed: float = 25.0, n_lanes: int = 1,
                vehicles: dict[int, dict[str, tuple[float, float]]] | None = None,
                available: tuple[str, ...] | None = None, x: float = 100.0,
                headways: Headways = DEFAULT_HEADWAYS) -> Scene:
    """A scene by hand: ``vehicles[lane] = {"ahead": (distance, speed), "behind": (...)}``."""
    vehicles = vehicles or {}
    lanes, k = [], 1
    for i in range(n_lanes):
        spec = vehicles.get(i, {})
        nbs = {}
        for where in ("ahead", "behind"):
            if where in spec:
                d, v = spec[where]
                nbs[where] = Neighbour(id=f"veh{k}", distance=d, speed=v)
                k += 1
            else:
                nbs[where] = None
        lanes.append(LaneView(i, nbs["ahead"], nbs["behind"]))
    ego = Ego(lane=ego_lane, x=x, speed=speed)
    if available is None:
        avail = ["IDLE"]
        if ego_lane > 0:
            avail.insert(0, "LANE_LEFT")
        if ego_lane < n_lanes - 1:
            avail.append("LANE_RIGHT")
        if speed < MAX_SPEED:
            avail.append("FASTER")
        if speed > MIN_SPEED:
            avail.append("SLOWER")
        available = tuple(avail)
    return Scene(ego=ego, lanes=tuple(lanes), safety=assess(ego, tuple(lanes), headways),
                 available_actions=tuple(available))


@pytest.fixture
def scene_factory():
    """``build_scene`` as a fixture."""
    return build_scene


def rollout_scenes(lanes: int, density: float, seed: int, steps: int,
                   env_id: str = "highway-fast-v0") -> list[Scene]:
    """Scenes along a seeded rollout with random actions (resets after a crash)."""
    rng = np.random.default_rng(seed)
    env = make_raw_env(env_id, {"lanes_count": lanes, "vehicles_density": density})
    try:
        env.reset(seed=seed)
        scenes = []
        for t in range(steps):
            scenes.append(Scene.from_env(env))
            _, _, term, trunc, _ = env.step(int(rng.integers(5)))
            if term or trunc:
                env.reset(seed=seed + 1000 + t)
        return scenes
    finally:
        env.close()


@pytest.fixture
def rollout():
    """``rollout_scenes`` as a fixture."""
    return rollout_scenes


@pytest.fixture(scope="session")
def env_scenes() -> list[Scene]:
    """Real highway-env states: several lane counts, densities and seeds."""
    out: list[Scene] = []
    for lanes in (1, 2, 4):
        for density in (1.0, 2.5):
            for seed in (0, 1):
                out += rollout_scenes(lanes, density, seed, steps=10)
    return out


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory) -> Path:
    """One tiny DQN run (rules backend, combined reward), shared read-only."""
    from offline_llmrl.train import TrainConfig, train

    root = tmp_path_factory.mktemp("shared_run")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OFFLINE_LLMRL_CACHE", str(root / "decisions.sqlite"))
        cfg = TrainConfig.from_dict(dict(algo="dqn", backend="rules", reward="combined", timesteps=64,
                          hyperparams=DQN_TINY, checkpoint_every=0, progress_bar=False))
        train(cfg, root / "run", argv=["offline-llmrl", "train", "--algo", "dqn"])
    return root / "run"


def _snapshot(folder: Path) -> dict[str, tuple[int, int, bytes]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def snapshot():
    """``snapshot(folder)``: every file under it with size, mtime and content."""
    return _snapshot
