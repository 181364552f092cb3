"""What an episode was: its per-step facts for the judges, and the statistics of a training run."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from offline_llmrl.scene import Scene, time_headway

# who paid a step's LLM term: the model (``llm``, in time or by a late correction), the cache of
# its answers, its reward student, a stand-in driver asked for by name (``stand_in``), or
# nothing (``none``: no LLM term, a step the model's answer never reached)
SOURCES = ("llm", "cache", "student", "stand_in", "none")
# the same as episodes.csv files written before the stand-in had its name called them
LEGACY_SOURCES = {"cold": "stand_in"}


@dataclass
class EpisodeStats:
    """One training episode's row of ``episodes.csv``, summed step by step by the wrappers."""

    env_return: float = 0.0
    shaped_return: float = 0.0
    length: int = 0
    agree: int = 0
    asked: int = 0
    invalid: int = 0
    lane_changes: int = 0
    speed_sum: float = 0.0
    collision: bool = False
    actions: list[str] = field(default_factory=list)
    llm_calls: int = 0  # model calls made for this episode's states
    sources: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SOURCES, 0))
    open: int = 0  # steps whose LLM answer is still out: the row waits for them
    ended: bool = False

    def add(self, action: str, lane_change: bool, env_reward: float, shaped: float, speed: float,
            crashed: bool) -> None:
        """One step; ``lane_change`` from ``scene.is_lane_change`` on the scene it was taken in."""
        self.env_return += env_reward
        self.shaped_return += shaped
        self.length += 1
        self.speed_sum += speed
        self.collision |= crashed
        self.lane_changes += lane_change
        self.actions.append(action)

    def summary(self) -> dict[str, Any]:
        return {
            "env_return": self.env_return,
            "shaped_return": self.shaped_return,
            "length": self.length,
            "llm_agreement": self.agree / self.asked if self.asked else float("nan"),
            "llm_invalid": self.invalid,
            "lane_changes": self.lane_changes,
            "mean_speed": self.speed_sum / max(self.length, 1),
            "collision": int(self.collision),
            "llm_calls": self.llm_calls,
            **{f"from_{k}": v for k, v in self.sources.items()},
        }


@dataclass(frozen=True)
class StepFact:
    """One step as the recorder saw it: the scene before the action and after the step."""

    time_s: float  # when the action was taken, from the episode start
    action: str
    lane_before: int
    lane: int
    speed_before: float  # [m/s]
    speed: float  # [m/s], after the step
    headway_s: float | None  # after the step; None: no car ahead
    change_safe: bool | None  # the scene's safety verdict for the lane moved into; None: no move
    crashed: bool
    env_reward: float = 0.0

    @classmethod
    def from_scenes(cls, index: int, dt: float, action: str, before: Scene, after: Scene,
                    env_reward: float = 0.0) -> StepFact:
        change_safe = None
        if after.ego.lane != before.ego.lane:
            flag = (before.safety.lane_left if after.ego.lane < before.ego.lane
                    else before.safety.lane_right)
            change_safe = bool(flag)
        return cls(time_s=index * dt, action=action, lane_before=before.ego.lane,
                   lane=after.ego.lane, speed_before=before.ego.speed, speed=after.ego.speed,
                   headway_s=time_headway(after), change_safe=change_safe,
                   crashed=after.crashed, env_reward=float(env_reward))

    @property
    def lane_change(self) -> str | None:
        """The lane the ego moved to in this step, as the text says it; None: it stayed."""
        if self.lane == self.lane_before:
            return None
        return "Left" if self.lane < self.lane_before else "Right"


@dataclass
class Episode:
    """The recorded facts of one episode; what the judges read."""

    dt: float  # seconds per step (1 / policy_frequency)
    lanes_count: int
    start_lane: int
    start_speed: float
    facts: list[StepFact] = field(default_factory=list)
    terminated: bool = False
    truncated: bool = False

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON: the facts as rows, so a set of episodes can be stored and judged again."""
        return {"dt": self.dt, "lanes_count": self.lanes_count, "start_lane": self.start_lane,
                "start_speed": self.start_speed, "terminated": self.terminated,
                "truncated": self.truncated,
                "facts": [[getattr(f, k.name) for k in fields(StepFact)] for f in self.facts]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Episode:
        names = [k.name for k in fields(StepFact)]
        facts = [StepFact(**dict(zip(names, row, strict=True))) for row in data["facts"]]
        return cls(dt=data["dt"], lanes_count=data["lanes_count"], start_lane=data["start_lane"],
                   start_speed=data["start_speed"], facts=facts, terminated=data["terminated"],
                   truncated=data["truncated"])

    @property
    def duration_s(self) -> float:
        return len(self.facts) * self.dt

    @property
    def collision(self) -> bool:
        return any(f.crashed for f in self.facts)

    @property
    def collision_time_s(self) -> float | None:
        return next((f.time_s for f in self.facts if f.crashed), None)

    @property
    def lane_changes(self) -> int:
        """Lane moves the judge saw happen (the timeline's lane-change lines)."""
        return sum(f.lane_change is not None for f in self.facts)

    @property
    def mean_speed(self) -> float:
        return sum(f.speed for f in self.facts) / len(self.facts) if self.facts else self.start_speed

    @property
    def min_headway_s(self) -> float | None:
        hs = [f.headway_s for f in self.facts if f.headway_s is not None]
        return min(hs) if hs else None

    def longest_close_run(self, threshold_s: float) -> int:
        """Most consecutive steps with a time headway under ``threshold_s``."""
        best = run = 0
        for f in self.facts:
            run = run + 1 if f.headway_s is not None and f.headway_s < threshold_s else 0
            best = max(best, run)
        return best
