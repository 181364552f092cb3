"""Shared fixtures: an isolated decision cache, hand-built scenes, real env scenes, a tiny run."""

from __future__ import annotations

import importlib.util
import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    # a worker of `pytest -n N` shares the cores with N - 1 others: one llama.cpp thread and one
    # torch/OpenMP thread each (set before torch or llama.cpp is imported), so N workers use N
    # cores instead of fighting over them
    for _var in ("OFFLINE_LLMRL_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import sys
import threading
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from offline_llmrl.backends.rules import RulesBackend
from offline_llmrl.decision import Decision, DecisionRequest
from offline_llmrl.env import make_raw_env
from offline_llmrl.projection import LEVELS
from offline_llmrl.prompts import ROUTE_RULE
from offline_llmrl.scene import DEFAULT_HEADWAYS, Ego, Headways, LaneView, Neighbour, Scene, assess

DQN_TINY = {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 10, "buffer_size": 500}
MIN_SPEED, MAX_SPEED = 20.0, 30.0  # highway-env's default target speeds for the ego


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    """No test writes the decision cache in the home folder, nor SB3's own logger folder (an
    empty ``SB3-<time>`` for every model that learns without a log folder) in the system temp."""
    monkeypatch.setenv("OFFLINE_LLMRL_CACHE", str(tmp_path / "decisions.sqlite"))
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))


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
    from offline_llmrl.training import TrainConfig, train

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


READ_ORDER = ("FASTER", "IDLE", "more room", "LANE_LEFT", "LANE_RIGHT", "SLOWER")


def read_lookahead_text(text: str, actions: tuple[str, ...]) -> str:
    """The action a reader of the look-ahead text picks by the rules it states: the prompt's
    "How to decide" (the best mark; among crashes the latest; then FASTER, IDLE, the lane
    change with more room, the other, SLOWER) and, where there is a goal, the route rule's line
    before it (no crash; on route, the least late, gives up; then the mark; an action marked
    away from the goal after the others). A text without the route rule's line (the highway's,
    or a scenario's with the line taken out) is read by "How to decide" alone."""
    lines = text.splitlines()
    line = next(x for x in lines if x.startswith("Actions, "))
    ruled = ROUTE_RULE in lines
    keys = {}
    for a in actions:
        mark = line.split(f"{a} (", 1)[1].split(")", 1)[0]
        level_text, _, when = mark.split(",")[0].partition(" in ")  # "crash in 1.5 s"
        level, later = LEVELS.index(level_text), -float(when.removesuffix(" s") or 0)
        order = READ_ORDER.index("more room" if "more room" in mark else a)
        if "late for the goal by " in mark:
            route = (1, float(mark.split("late for the goal by ")[1].split(" s")[0]))
        else:
            route = (2, 0.0) if "gives up the goal" in mark else (0, 0.0)
        away = "away from the goal" in mark
        keys[a] = ((level == len(LEVELS) - 1, later, route, level, away, order) if ruled
                   else (level, later, order))
    return min(actions, key=keys.__getitem__)


@pytest.fixture
def snapshot():
    """``snapshot(folder)``: every file under it with size, mtime and content."""
    return _snapshot


def cli(*args: object) -> int:
    """``offline-llmrl ARGS`` in this process; its exit code."""
    from offline_llmrl.cli import main

    argv = sys.argv
    sys.argv = ["offline-llmrl", *map(str, args)]
    try:
        main()
    except SystemExit as e:
        return int(e.code or 0)
    finally:
        sys.argv = argv
    return 0


@pytest.fixture(scope="module")
def fewer_resamples():
    """Reports of tiny grids bootstrap with 200 resamples, not 2000 (module-wide)."""
    from offline_llmrl.experiments import stats

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stats, "REPS", 200)
        yield


class Counting:
    """The rules backend, counting its calls; ``invalid``: each answer flagged as a failed call
    whose ``on_error`` fallback is the rules answer (what the openai backend does)."""

    name = "rules"
    model_id = "rules-counting"

    def __init__(self, invalid: bool = False) -> None:
        self.rules, self.calls, self.invalid = RulesBackend(), 0, invalid

    def decide(self, request: DecisionRequest) -> Decision:
        self.calls += 1
        d = self.rules.decide(request)
        if self.invalid:
            d.valid = False
        return d


class Gated(Counting):
    """The rules backend, holding each answer until the step after the one that asked has
    returned, or until the labeller blocks to wait for it: every answer reaches the env after
    its step, and one that nothing waits for is still out, however fast or busy the machine."""

    def __init__(self, invalid: bool = False) -> None:
        super().__init__(invalid)
        self._steps = threading.Condition()
        self.started = self.returned = 0  # steps of the watched env begun, and returned
        self.waited_for = 0  # blocking collects under way

    def decide(self, request: DecisionRequest) -> Decision:
        with self._steps:
            asked_in = self.started  # the step under way when the call was made (or a later one)
            # the timeout only keeps a broken run from hanging; no answer waits on a clock
            assert self._steps.wait_for(
                lambda: self.returned > asked_in or self.waited_for > 0, timeout=120)
        return super().decide(request)

    def _notify(self, **change: int) -> None:
        with self._steps:
            for k, d in change.items():
                setattr(self, k, getattr(self, k) + d)
            self._steps.notify_all()

    def watch(self, env):
        """Counts the steps of ``env`` (its own ``step``, the outermost the agent calls) and the
        times its labeller blocks for the answers still out."""
        step, collect = env.step, env.labeller.collect

        def counted(action):
            self._notify(started=1)
            try:
                return step(action)
            finally:
                self._notify(returned=1)

        def collecting(block=False, tickets=None):
            if block:
                self._notify(waited_for=1)
            try:
                return collect(block=block, tickets=tickets)
            finally:
                if block:
                    self._notify(waited_for=-1)

        env.step, env.labeller.collect = counted, collecting
        return env


def cold_llama_config(tmp_path: Path, monkeypatch, hyperparams: dict, checkpoint_every: int = 0):
    """A 120-step amortized DQN run's config on the bundled model, from an untrained student and
    an empty decision cache, under the budget pace with the prompt's twin as the stand-in (the
    mechanics of the budget and the late answers); skips where llama-cpp-python or the model is
    missing."""
    pytest.importorskip("llama_cpp")
    from offline_llmrl.config import TrainConfig
    from offline_llmrl.models import default_model_path

    if not default_model_path().exists():
        pytest.skip("bundled model missing (offline-llmrl models fetch)")
    monkeypatch.setenv("OFFLINE_LLMRL_CACHE", str(tmp_path / "cold.sqlite"))
    return TrainConfig.from_dict({
        "timesteps": 120, "hyperparams": hyperparams, "checkpoint_every": checkpoint_every,
        "progress_bar": False, "env_config": {"duration": 10}, "reward": {"name": "combined"},
        "sim": "highway-env",  # the episodes these runs' counts were sized on
        "llm": {"backend": "llama", "prompt": "adapter-default", "budget": 0.2,
                "student": "fresh", "pace": "budget", "stand_in": "twin"}})


def budget_labeller(*args, **kwargs):
    """An ``AmortizedLabeller`` under ``pace="budget"`` (never waiting for the model) with the
    prompt's twin as its stand-in unless told otherwise: the budget's own mechanics."""
    from offline_llmrl.rewards.amortized import AmortizedLabeller

    kwargs.setdefault("pace", "budget")
    kwargs.setdefault("stand_in", "twin")
    return AmortizedLabeller(*args, **kwargs)


CHEAP_SHARED = {"fewer_resamples"}  # module-scoped, but nothing to build


def pytest_collection_modifyitems(config, items):
    """Under ``pytest -n N --dist loadgroup``: the tests that share a module-scoped fixture (a
    loaded model, a server, a trained grid) run on one worker, so it is built once; the Ray
    tests run on one worker, one cluster at a time. Every other test goes where there is room."""
    for item in items:
        if item.get_closest_marker("xdist_group"):
            continue
        if "ray" in item.name.split("[")[0].split("_"):
            item.add_marker(pytest.mark.xdist_group("ray"))
            continue
        info = getattr(item, "_fixtureinfo", None)
        defs = info.name2fixturedefs if info is not None else {}
        if any(fd and fd[-1].scope == "module" and name not in CHEAP_SHARED
               for name, fd in defs.items()):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


def load_script(name: str) -> ModuleType:
    """``scripts/<name>.py`` as a module (scripts/ is no package), run once per call."""
    path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
