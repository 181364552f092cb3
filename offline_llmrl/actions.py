"""highway-env's meta-actions, by index and by name: the five of its lane-changing envs, and
each env's own set (``intersection-v0`` acts with SLOWER, IDLE, FASTER only, by indices 0-2)."""

from __future__ import annotations

from typing import Any

ACTION_NAMES: dict[int, str] = {0: "LANE_LEFT", 1: "IDLE", 2: "LANE_RIGHT", 3: "FASTER", 4: "SLOWER"}
ACTION_INDEX: dict[str, int] = {v: k for k, v in ACTION_NAMES.items()}
ACTIONS: tuple[str, ...] = tuple(ACTION_NAMES[i] for i in range(5))
ACTION_TEXT: dict[str, str] = {
    "LANE_LEFT": "change lane to the left of the current lane",
    "IDLE": "remain in the current lane with current speed",
    "LANE_RIGHT": "change lane to the right of the current lane",
    "FASTER": "accelerate the vehicle",
    "SLOWER": "decelerate the vehicle",
}


def env_actions(env: Any) -> dict[int, str]:
    """The env's own action indices and their meta-action names (highway-env's
    ``action_type.actions``); an env without one (EnvPool's ports) acts with the five."""
    acts = getattr(getattr(getattr(env, "unwrapped", env), "action_type", None), "actions", None)
    if isinstance(acts, dict):
        return {int(k): str(v) for k, v in acts.items()}
    return dict(ACTION_NAMES)


def env_action_index(env: Any) -> dict[str, int]:
    """The env's own index of each meta-action it acts with."""
    return {name: i for i, name in env_actions(env).items()}
