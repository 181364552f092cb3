"""highway-env's five meta-actions, by index and by name."""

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
