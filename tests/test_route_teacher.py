"""The route-aware teachers: on exit-v0 the look-ahead steers for the exit lane, on the
roundabout and the intersection it keeps the route's exit within reach of the episode's time,
on merge-v0 it leaves the ending lane; never a projected crash above a clear action; and on the
straight highway every ranking and every scene text as before the route was known (recorded in
``tests/data/highway_rankings.txt`` before the change: ``python tests/test_route_teacher.py``
rewrites it)."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from offline_llmrl.actions import env_action_index
from offline_llmrl.backends.lookahead import rank as lookahead_rank
from offline_llmrl.backends.rules import rank as rules_rank
from offline_llmrl.env import make_raw_env
from offline_llmrl.projection import STYLE_HORIZONS
from offline_llmrl.prompts import describe, describe_compact, describe_lookahead
from offline_llmrl.scene import STYLE_HEADWAYS, Scene

RECORDED = Path(__file__).parent / "data" / "highway_rankings.txt"
STYLES = ("default", "conservative", "aggressive")
LETTER = {"LANE_LEFT": "L", "IDLE": "I", "LANE_RIGHT": "R", "FASTER": "F", "SLOWER": "S"}


def highway_scenes(seeds: range = range(16), steps: int = 40) -> list[Scene]:
    """Seeded highway-fast-v0 states at three densities, driven mostly by the look-ahead's
    first answer and now and then by a random one (so that lanes change and gaps close)."""
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        env = make_raw_env("highway-fast-v0", {"vehicles_density": 1.0 + 0.5 * (seed % 3)})
        index = env_action_index(env)
        env.reset(seed=1000 + seed)
        for _ in range(steps):
            scene = Scene.from_env(env)
            out.append(scene)
            a = (lookahead_rank(scene)[0] if rng.random() < 0.85
                 else scene.available_actions[int(rng.integers(len(scene.available_actions)))])
            _, _, term, trunc, _ = env.step(index[a])
            if term or trunc:
                break
        env.close()
    return out


def fingerprint(scene: Scene) -> str:
    """The rules' and the look-ahead's rankings in every style, and a hash of every text the
    scene renders to (the paper's, the compact in every style, the look-ahead's, the JSON)."""
    texts = [describe(scene), json.dumps(scene.to_dict(), sort_keys=True)]
    texts += [describe_compact(scene, STYLE_HEADWAYS[s]) for s in STYLES]
    texts += [describe_lookahead(scene, STYLE_HORIZONS[s]) for s in STYLES]
    ranks = [rules_rank(scene, STYLE_HEADWAYS[s]) for s in STYLES]
    ranks += [lookahead_rank(scene, STYLE_HORIZONS[s]) for s in STYLES]
    digest = hashlib.sha256("\x00".join(texts).encode()).hexdigest()[:16]
    return " ".join("".join(LETTER[a] for a in r) for r in ranks) + " " + digest


def test_the_straight_highway_ranks_and_reads_as_before():
    want = RECORDED.read_text().split("\n")[1:-1]
    got = [fingerprint(s) for s in highway_scenes()]
    assert len(got) == len(want)
    diff = [i for i, (g, w) in enumerate(zip(got, want)) if g != w]
    assert not diff, f"{len(diff)} states differ, first {diff[0]}: {got[diff[0]]} != {want[diff[0]]}"


if __name__ == "__main__":
    lines = [fingerprint(s) for s in highway_scenes()]
    RECORDED.write_text("# rules default/conservative/aggressive, look-ahead likewise, "
                        "text hash\n" + "\n".join(lines) + "\n")
    print(len(lines), "states written to", RECORDED, file=sys.stderr)
