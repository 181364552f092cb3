"""``Scene.from_env`` at junctions, side by side in one process: the paths computed over whole
arrays and the meeting test with its bounding-box shortcut (``offline_llmrl.junction`` today)
against the point-by-point reference they replaced (``lane.position`` and ``heading_at`` per
metre, every pair of paths measured), on the same seeded states of each junction env.

    python scripts/bench_scene.py [--states 40] [--repeats 5] [--json]

Both give the same scenes (checked here on every state); the figure is the time of one
``Scene.from_env`` and the ratio of the two.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offline_llmrl import junction  # noqa: E402
from offline_llmrl.env import make_raw_env  # noqa: E402
from offline_llmrl.scene import Scene  # noqa: E402

ENVS = ("intersection-v0", "roundabout-v0", "u-turn-v0")


def reference_path(network, vehicle, length: float = junction.PATH_RANGE):
    """The point-by-point path: one ``lane.position`` and ``heading_at`` call per metre."""
    pts, heads, lanes = [], [], []
    for index, s_from, s_to in junction._segments(network, vehicle, length):
        lane = network.get_lane(index)
        for s in np.arange(s_from, s_to, junction.PATH_STEP):
            pts.append(lane.position(float(s), 0.0))
            heads.append(lane.heading_at(float(s)))
            lanes.append(index)
            if len(pts) * junction.PATH_STEP >= length:
                return np.asarray(pts, float), np.asarray(heads, float), lanes
    if not pts:
        return np.zeros((0, 2)), np.zeros(0), []
    return np.asarray(pts, float), np.asarray(heads, float), lanes


def reference_meeting(ego_path, other_path):
    """Every pair of points measured, the nearest pair of the first run found by ``min``."""
    step, body, across = junction.PATH_STEP, junction.BODY, junction.MEET_ACROSS
    (pe, he), (po, ho) = ego_path[:2], other_path[:2]
    if not len(pe) or not len(po):
        return None
    d = np.linalg.norm(pe[:, None, :] - po[None, :, :], axis=2)
    turn = np.abs((he[:, None] - ho[None, :] + math.pi) % (2 * math.pi) - math.pi)
    alike = turn < junction.PARALLEL
    along = alike | (turn > math.pi - junction.PARALLEL)
    near = d < np.where(along, junction.MEET, across)
    near[: int(body / step)] &= ~alike[: int(body / step)]
    hits = np.argwhere(near)
    if not len(hits):
        return None
    i0 = hits[0][0]
    run = hits[hits[:, 0] <= i0 + int(2 * across / step)]
    i, j = min(run, key=lambda ij: (d[ij[0], ij[1]], ij[0]))
    ego_d, their_d = i * step, j * step
    return round(float(ego_d), 3), round(float(their_d), 3), bool(alike[i, j] and their_d < body)


def states(env_id: str, n: int):
    """``n`` live states of seeded episodes with random actions (the env at each in turn)."""
    env = make_raw_env(env_id, {})
    rng = np.random.default_rng(0)
    seed = 0
    while n > 0:
        env.reset(seed=seed)
        seed += 1
        for _ in range(8):
            yield env
            n -= 1
            if n <= 0:
                break
            _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
            if term or trunc:
                break
    env.close()


def time_scene(env, repeats: int) -> float:
    t0 = time.perf_counter()
    for _ in range(repeats):
        Scene.from_env(env)
    return (time.perf_counter() - t0) / repeats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=40, help="states per env")
    ap.add_argument("--repeats", type=int, default=5, help="scenes timed per state and variant")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    fast = (junction.path, junction.meeting)
    slow = (reference_path, reference_meeting)
    rows = {}
    for env_id in ENVS:
        t_fast, t_slow = [], []
        for env in states(env_id, args.states):
            junction.path, junction.meeting = slow
            want = Scene.from_env(env).to_dict()
            t_slow.append(time_scene(env, args.repeats))
            junction.path, junction.meeting = fast
            assert Scene.from_env(env).to_dict() == want, env_id  # the same scene
            t_fast.append(time_scene(env, args.repeats))
        ref, new = statistics.mean(t_slow) * 1e3, statistics.mean(t_fast) * 1e3
        rows[env_id] = {"states": len(t_fast), "reference_ms": round(ref, 2),
                        "vectorised_ms": round(new, 2), "ratio": round(ref / new, 2)}
    out = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "scene_from_env": rows}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"Scene.from_env at junctions ({out['machine']}):")
    for env_id, r in rows.items():
        print(f"  {env_id:16s} point by point {r['reference_ms']:6.2f} ms   vectorised "
              f"{r['vectorised_ms']:6.2f} ms   {r['ratio']:.2f}x  ({r['states']} states)")


if __name__ == "__main__":
    main()
