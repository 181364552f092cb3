"""EnvPool's C++ ports of highway-env, behind highway-env's gym API.

``EnvPoolBatch`` holds one EnvPool of n envs; ``EnvPoolBatch.slot(i)`` is env i as a
``gymnasium.Env`` (what the shaping wrappers, ``Monitor`` and SB3 step), and
``build.BatchedVecEnv`` steps all n in one EnvPool call before the per-env wrappers read their
results. EnvPool returns the Kinematics observation (presence, x, y, vx, vy, normalized and
clipped as highway-env's) and ``info`` with speed and crashed, not road objects, so each slot
keeps what the scene needs: the observation of ``SCENE_VEHICLES`` vehicles (the agent sees its
first ``observation.vehicles_count`` rows, which are highway-env's observation of that many
vehicles), the ego's speed and crash, and the ego's target-speed index, tracked from the actions
as highway-env's ``MDPVehicle`` sets it. ``kinematics()`` hands that to ``Scene.from_env``.

Only the straight highway (``highway-v0``, ``highway-fast-v0``) is read right from the
observation; EnvPool's other ports are refused here with the reason (``NOT_READ``: what each
one observes leaves out the road or the vehicles the scene needs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from offline_llmrl.actions import ACTION_INDEX, ACTION_NAMES
from offline_llmrl.errors import OfflineLLMRLError

SIMS = ("highway-env", "envpool")
DEFAULT_SIM = "highway-env"  # the reference: every evaluation, and training where no port is
PORTED = ("highway-fast-v0", "highway-v0")  # EnvPool ports whose scene the observation reads
# EnvPool 1.2.5's other ports of highway-env, and why the scene cannot be read from what they
# observe (their observation is fixed: none takes an ``observation`` setting)
NOT_READ = {
    "merge-v0": ("its observation is 5 vehicles of Kinematics with the ego's x clipped at "
                 "200 m: the ramp and where it ends (230-310 m) are not in it (its "
                 "debug_states() hold every vehicle's absolute state, from which a shadow of "
                 "highway-env's road could read the scene; that reading is not built)"),
    "roundabout-v0": ("its port starts every episode from one fixed scene whatever the seed "
                      "(the ego and 4 cars at set places, speeds and exits, no random draw; "
                      "highway-env draws them), so an agent trained on it learns one episode; "
                      "and its observation is 5 vehicles of Kinematics, without the ring or "
                      "the cars' routes"),
    "exit-v0": ("its port starts every episode from one fixed scene whatever the seed (the "
                "ego at 30 m in the left lane, 20 cars at set places and speeds), so an agent "
                "trained on it learns one episode, not highway-env's random traffic"),
    "intersection-v0": ("its port starts every episode from one fixed scene whatever the seed "
                        "(5 cars at set places with set destinations, none spawned later; "
                        "highway-env starts 10 and spawns more), so an agent trained on it "
                        "learns one episode; and its observation is 15 vehicles of Kinematics "
                        "with headings but not their routes"),
    "two-way-v0": ("its port starts every episode from one fixed scene whatever the seed "
                   "(highway-env draws the cars' places), so an agent trained on it learns one "
                   "episode; and its observation is a 3 x 3 x 5 time-to-collision grid, with "
                   "no vehicle, so no oncoming car, in it"),
    "u-turn-v0": ("its observation is a 3 x 3 x 16 time-to-collision grid: no vehicle is in "
                  "it"),
}
SCENE_VEHICLES = 15  # rows of the observation the scene reads (the agent's own keep their count)
LANE_WIDTH = 4.0  # [m], highway-env's AbstractLane.DEFAULT_WIDTH
MAX_SPEED = 40.0  # [m/s], highway-env's Vehicle.MAX_SPEED: the normalization ranges
X_RANGE = 5.0 * MAX_SPEED  # [m]: x in [-200, 200] (also the perception distance)
V_RANGE = 2.0 * MAX_SPEED  # [m/s]: vx, vy in [-80, 80]
BEHIND_SEEN = 10.0  # [m]: highway-env's observation keeps vehicles less than 2 lengths behind
ON_LANE = LANE_WIDTH / 2 + 1.0  # [m]: Road.neighbour_vehicles' on_lane margin of 1 m
TARGET_SPEEDS = (20.0, 25.0, 30.0)  # [m/s], MDPVehicle.DEFAULT_TARGET_SPEEDS
CHANGING_LANE_VY = 0.3  # [m/s]: a neighbour moving sideways faster than this changes lane
EXTRA = "envpool"  # the pip extra that installs EnvPool

# highway-env config keys that EnvPool's highway ports take under the same name
_SAME = ("lanes_count", "vehicles_count", "controlled_vehicles", "duration",
         "simulation_frequency", "policy_frequency", "ego_spacing", "vehicles_density",
         "collision_reward", "right_lane_reward", "high_speed_reward", "lane_change_reward",
         "normalize_reward", "offroad_terminal", "screen_width", "screen_height", "scaling")
_KINEMATICS = {"type": "Kinematics", "vehicles_count": None, "features": None,
               "absolute": False, "normalize": True, "clip": True, "order": "sorted",
               "see_behind": False, "features_range": None, "observe_intentions": False,
               "include_obstacles": True}
_FEATURES = ["presence", "x", "y", "vx", "vy"]


class SimError(OfflineLLMRLError):
    """A simulator, env or setting the chosen simulator cannot run."""


def check_sim(sim: str, flag: str = "--sim") -> None:
    if sim not in SIMS:
        raise SimError(f"unknown {flag} {sim!r}; choose one of {', '.join(SIMS)}")


def _envpool() -> Any:
    try:
        import envpool
    except ImportError:
        raise SimError("--sim envpool needs EnvPool: pip install 'offline-llmrl[envpool]' "
                       "(wheels for Python 3.11-3.13 on Linux x86_64); or train with "
                       "--sim highway-env") from None
    return envpool


def envpool_available() -> bool:
    """Whether EnvPool is installed, without importing it (its import takes seconds: it
    registers every env family it ships)."""
    import importlib.util

    try:
        return importlib.util.find_spec("envpool") is not None
    except (ImportError, ValueError):  # a stubbed or half-removed module
        return False


def default_sim(env_id: str) -> str:
    """What trains a run that names no sim: EnvPool's port for the envs in ``PORTED`` where
    EnvPool is installed (the default set-up installs it), else highway-env. Its agents drive
    no worse on highway-env's evaluation than highway-env's own (``experiments/sim.yml``,
    ``offline-llmrl compare parity``), at a fraction of the wall time. The run's ``config.yml``
    records the sim it resolved to."""
    return "envpool" if env_id in PORTED and envpool_available() else DEFAULT_SIM


def _observation(env_id: str, obs: Any) -> int:
    """The agent's vehicle count of an ``observation:`` setting EnvPool can give."""
    if not isinstance(obs, dict):
        raise SimError(f"{env_id} config observation: expected a mapping, got {obs!r}")
    for key, value in obs.items():
        if key not in _KINEMATICS:
            raise SimError(f"EnvPool's {env_id} gives the Kinematics observation only; "
                           f"observation.{key} is not one of its settings: train with "
                           "--sim highway-env")
        want = _KINEMATICS[key]
        if key == "features" and value is not None and list(value) != _FEATURES:
            raise SimError(f"EnvPool's {env_id} observes the features {_FEATURES} only, not "
                           f"{list(value)}: train with --sim highway-env")
        if key not in ("vehicles_count", "features") and want is not None and value != want:
            raise SimError(f"EnvPool's {env_id} observes with observation.{key}={want!r} only, "
                           f"not {value!r}: train with --sim highway-env")
        if key == "features_range" and value is not None:
            raise SimError(f"EnvPool's {env_id} normalizes with highway-env's default ranges "
                           "only; observation.features_range is not one of its settings: "
                           "train with --sim highway-env")
    n = obs.get("vehicles_count", 5)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100:
        raise SimError(f"{env_id} config observation.vehicles_count: expected a whole number "
                       f"from 1 to 100, got {n!r}")
    return n


def envpool_settings(env_id: str, config: dict[str, Any] | None = None
                     ) -> tuple[dict[str, Any], int, Any]:
    """EnvPool's keyword settings of a highway-env ``config`` (already checked against
    highway-env's own keys), the agent's observed vehicle count, and EnvPool's spec of them.
    A key EnvPool lacks, or a value it refuses, is an error naming it, before anything is
    made."""
    envpool = _envpool()
    if env_id not in PORTED:
        why = NOT_READ.get(env_id, "EnvPool reads the scene on the straight highway only")
        raise SimError(f"--sim envpool trains {', '.join(PORTED)}, not {env_id}: {why}; train "
                       "it with --sim highway-env")
    config = dict(config or {})
    kw: dict[str, Any] = {}
    agent_n = 5
    for key, value in config.items():
        if key in _SAME:
            kw[key] = value
        elif key == "reward_speed_range":
            kw["reward_speed_low"], kw["reward_speed_high"] = (float(v) for v in value)
        elif key == "initial_lane_id":
            kw[key] = -1 if value is None else int(value)
        elif key == "centering_position":
            kw["centering_position_x"], kw["centering_position_y"] = (float(v) for v in value)
        elif key == "observation":
            agent_n = _observation(env_id, value)
        elif key == "action" and value == {"type": "DiscreteMetaAction"}:
            continue
        else:
            raise SimError(f"EnvPool's {env_id} has no setting {key!r}; train with "
                           "--sim highway-env, or leave it out")
    if kw.get("controlled_vehicles", 1) != 1:
        raise SimError(f"EnvPool's {env_id} runs one controlled vehicle here, not "
                       f"controlled_vehicles={kw['controlled_vehicles']}: leave "
                       "controlled_vehicles out, or train with --sim highway-env")
    spec = envpool.make_spec(env_id)
    steps = float(kw.get("duration", spec.config.duration)) * int(
        kw.get("policy_frequency", spec.config.policy_frequency))
    kw["max_episode_steps"] = max(1, math.ceil(steps))
    if "duration" in kw:
        kw["duration"] = max(1, math.ceil(float(kw["duration"])))
    kw["observation_vehicles_count"] = max(agent_n, SCENE_VEHICLES)
    try:
        made = envpool.make_spec(env_id, **kw)
    except (ValueError, TypeError) as e:
        raise _refused(env_id, config, e) from None
    return kw, agent_n, made


def _refused(env_id: str, config: dict[str, Any], error: Exception) -> SimError:
    """EnvPool's refusal of ``config`` in one line, naming the key it refuses on its own."""
    culprit = None
    for key in config if len(config) > 1 else ():
        try:
            envpool_settings(env_id, {key: config[key]})
        except (SimError, ValueError, TypeError):
            culprit = key
            break
    if culprit is None and len(config) == 1:
        culprit = next(iter(config))
    what = f"{culprit}={config[culprit]!r}" if culprit is not None else f"{config}"
    fix = f"change {culprit} or leave it out" if culprit is not None else "change one of them"
    return SimError(f"EnvPool's {env_id} refuses {what} ({str(error).splitlines()[0]}); {fix}, "
                    "or train with --sim highway-env")


def speed_index(speed: float, speeds: Sequence[float] = TARGET_SPEEDS) -> int:
    """highway-env's ``MDPVehicle.speed_to_index``: the nearest target speed's index."""
    x = (speed - speeds[0]) / (speeds[-1] - speeds[0])
    return int(np.clip(np.round(x * (len(speeds) - 1)), 0, len(speeds) - 1))


class SpeedTracker:
    """The ego's target-speed index, as highway-env's ``MDPVehicle`` keeps it: set from the
    speed at creation, and on FASTER (SLOWER) to the index of the current speed plus (minus)
    one; the available actions and the look-ahead's target speed follow from it."""

    def __init__(self, speeds: Sequence[float] = TARGET_SPEEDS) -> None:
        self.speeds = tuple(float(s) for s in speeds)
        self.index = 0

    def reset(self, speed: float) -> None:
        self.index = speed_index(speed, self.speeds)

    def act(self, action: str, speed: float) -> None:
        if action in ("FASTER", "SLOWER"):
            step = 1 if action == "FASTER" else -1
            self.index = int(np.clip(speed_index(speed, self.speeds) + step, 0,
                                     len(self.speeds) - 1))

    @property
    def target_speed(self) -> float:
        return self.speeds[self.index]


class ObservedEgo:
    """What highway-env's ego vehicle tells the wrappers: its speed and whether it crashed."""

    def __init__(self) -> None:
        self.speed = 0.0
        self.crashed = False


def ego_lane(obs: np.ndarray, lanes: int) -> int:
    """The ego's lane from its (absolute) row: the nearest lane centre."""
    y = float(obs[0, 2]) * LANE_WIDTH * lanes
    return int(np.clip(round(y / LANE_WIDTH), 0, lanes - 1))


def available_actions(lane: int, lanes: int, index: int, n_speeds: int = len(TARGET_SPEEDS)
                      ) -> list[int]:
    """highway-env's ``DiscreteMetaAction.get_available_actions`` on a straight road."""
    out = [ACTION_INDEX["IDLE"]]
    if lane > 0:
        out.append(ACTION_INDEX["LANE_LEFT"])
    if lane < lanes - 1:
        out.append(ACTION_INDEX["LANE_RIGHT"])
    if index < n_speeds - 1:
        out.append(ACTION_INDEX["FASTER"])
    if index > 0:
        out.append(ACTION_INDEX["SLOWER"])
    return sorted(out)


def kinematics(obs: np.ndarray, lanes: int, speed: float, crashed: bool,
               tracker: SpeedTracker) -> dict[str, Any]:
    """What ``Scene.from_observation`` reads: the observation and the ego's own state."""
    lane = ego_lane(obs, lanes)
    return {"obs": obs, "lanes": lanes, "speed": float(speed), "crashed": bool(crashed),
            "available": tuple(ACTION_NAMES[a] for a in available_actions(lane, lanes,
                                                                           tracker.index)),
            "target_speed": tracker.target_speed, "target_speeds": tracker.speeds,
            "behind_seen": BEHIND_SEEN}


class EnvPoolBatch:
    """One EnvPool of ``n`` envs of ``env_id``; env i is seeded ``seed + i``.

    EnvPool fixes seeds when it is made (its ``reset(seed=...)`` is ignored), so a seeded
    reset (``slot(i).reset(seed=s)``) makes the pool anew with env i's new seed, and the episode
    is seed s's first, as in highway-env. That restarts every env of the pool: SB3 seeds once,
    at the first reset, when every env starts its first episode anyway.
    """

    def __init__(self, env_id: str, config: dict[str, Any] | None = None, n: int = 1,
                 seed: int | None = None) -> None:
        self.env_id = env_id
        self.kw, self.agent_n, spec = envpool_settings(env_id, config)
        self.n = n
        self.lanes = int(spec.config.lanes_count)
        base = int(np.random.randint(0, 2**31 - n)) if seed is None else int(seed)
        self.seeds = [base + i for i in range(n)]
        self.config = self._config(spec.config)
        self.obs = np.zeros((n, self.kw["observation_vehicles_count"], 5), np.float32)
        self.speed = np.zeros(n)
        self.crashed = np.zeros(n, bool)
        self.trackers = [SpeedTracker() for _ in range(n)]
        self.stepped: list[tuple[Any, ...] | None] = [None] * n
        self._pool = None
        self._make()

    @staticmethod
    def _config(c: Any) -> dict[str, Any]:
        """The pool's settings under highway-env's names (what the wrappers read)."""
        out = {k: getattr(c, k) for k in _SAME if hasattr(c, k)}
        out["reward_speed_range"] = [float(c.reward_speed_low), float(c.reward_speed_high)]
        out["observation"] = {"type": "Kinematics"}
        return out

    def _make(self) -> None:
        if self._pool is not None:
            self._pool.close()
        self._pool = _envpool().make(self.env_id, env_type="gymnasium", num_envs=self.n,
                                     env_seed=list(self.seeds), **self.kw)
        # every env starts its seed's first episode now: a pool env never reset would spend
        # its first step on that reset
        obs, info = self._pool.reset()
        for row, e in enumerate(info["env_id"]):
            self._start(int(e), obs, info, row)

    def _start(self, i: int, obs: np.ndarray, info: dict[str, Any], row: int) -> None:
        self._take(i, obs, info, row)
        self.trackers[i].reset(self.speed[i])
        self.stepped[i] = None

    def slot(self, i: int) -> EnvPoolEnv:
        return EnvPoolEnv(self, i)

    def _take(self, i: int, obs: np.ndarray, info: dict[str, Any], row: int) -> None:
        self.obs[i] = obs[row]
        self.speed[i] = float(info["speed"][row])
        self.crashed[i] = bool(info["crashed"][row])

    def reset_one(self, i: int, seed: int | None = None) -> np.ndarray:
        if seed is not None:  # a seeded reset is that seed's first episode, every time
            self.seeds[i] = int(seed)
            self._make()
        else:
            obs, info = self._pool.reset(np.array([i], dtype=np.int32))
            self._start(i, obs, info, 0)
        return self.obs[i, :self.agent_n].copy()

    def _result(self, i: int, obs: np.ndarray, rew: Any, term: Any, trunc: Any,
                info: dict[str, Any], row: int, action: int) -> tuple[Any, ...]:
        self.trackers[i].act(ACTION_NAMES[int(action)], self.speed[i])
        self._take(i, obs, info, row)
        return (self.obs[i, :self.agent_n].copy(), float(rew[row]), bool(term[row]),
                bool(trunc[row]), {"speed": self.speed[i], "crashed": bool(self.crashed[i])})

    def step_all(self, actions: np.ndarray) -> None:
        """Steps every env in one EnvPool call; each slot's ``step`` then returns its part."""
        actions = np.asarray(actions, dtype=np.int32).reshape(self.n)
        obs, rew, term, trunc, info = self._pool.step(actions)
        rows = {int(e): r for r, e in enumerate(info["env_id"])}
        for i in range(self.n):
            self.stepped[i] = self._result(i, obs, rew, term, trunc, info, rows[i], actions[i])

    def step_one(self, i: int, action: int) -> tuple[Any, ...]:
        stepped, self.stepped[i] = self.stepped[i], None
        if stepped is not None:
            return stepped
        ids = np.array([i], dtype=np.int32)
        obs, rew, term, trunc, info = self._pool.step(np.array([int(action)], np.int32), ids)
        return self._result(i, obs, rew, term, trunc, info, 0, action)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None


class EnvPoolEnv(gym.Env):
    """Env i of an ``EnvPoolBatch`` with highway-env's gym API: Kinematics observation of the
    agent's vehicle count, discrete meta-actions, ``info`` with speed and crashed,
    ``vehicle.speed``/``vehicle.crashed`` and ``config`` as the wrappers read them, and
    ``kinematics()`` for the scene."""

    metadata = {"render_modes": []}
    sim = "envpool"

    def __init__(self, batch: EnvPoolBatch, i: int) -> None:
        self.batch, self.i = batch, i
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (batch.agent_n, 5), np.float32)
        self.action_space = gym.spaces.Discrete(len(ACTION_NAMES))
        self.vehicle = ObservedEgo()
        self.config = batch.config
        self.spec = None

    def _sync(self) -> None:
        self.vehicle.speed = float(self.batch.speed[self.i])
        self.vehicle.crashed = bool(self.batch.crashed[self.i])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self.batch.reset_one(self.i, seed)
        self._sync()
        return obs, {"speed": self.vehicle.speed, "crashed": self.vehicle.crashed}

    def step(self, action):
        out = self.batch.step_one(self.i, int(action))
        self._sync()
        return out

    def get_available_actions(self) -> list[int]:
        k = self.kinematics()
        return [ACTION_INDEX[a] for a in k["available"]]

    def kinematics(self) -> dict[str, Any]:
        b = self.batch
        return kinematics(b.obs[self.i], b.lanes, b.speed[self.i], b.crashed[self.i],
                          b.trackers[self.i])

    def close(self) -> None:
        if self.batch.n == 1:
            self.batch.close()


def make_envpool_env(env_id: str, config: dict[str, Any] | None = None,
                     seed: int | None = None) -> EnvPoolEnv:
    """One EnvPool env of ``env_id`` as a gym env (its own pool of one)."""
    return EnvPoolBatch(env_id, config, 1, seed).slot(0)
