"""Record judged episodes for the judge's fine-tuning or its held-out check, and save them.

    python scripts/record_episodes.py --episodes 360 --seed 7 --no-drivers \
        --agents results/proxy-5k/cells/proxy-rules__seed0 ... --out agents.json

Drivers (``--drivers``, default ``finetune.judge.TRAIN_DRIVERS``; ``--no-drivers`` for none)
and trained agents (``--agents RUN ...``) drive in turn; the rules judge of each objective
(or ``--teacher``) labels every episode. The file is what ``finetune --task judge
--episodes-file`` and ``scripts/judge_heldout.py --episodes-file`` read.
"""

from __future__ import annotations

import argparse
import collections
import time
from pathlib import Path

from offline_llmrl.finetune.judge import (
    JUDGE_OBJECTIVES,
    TRAIN_DRIVERS,
    label_episodes,
    record_episodes,
    save_episodes,
)
from offline_llmrl.runs import RunFolder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, required=True)
    ap.add_argument("--seed", type=int, required=True, help="draws the episode seeds")
    ap.add_argument("--drivers", nargs="*", default=list(TRAIN_DRIVERS))
    ap.add_argument("--no-drivers", action="store_true", help="only the agents drive")
    ap.add_argument("--agents", nargs="*", default=[], help="trained run folders that drive too")
    ap.add_argument("--teacher", default="rules")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    drivers = [] if args.no_drivers else args.drivers
    agents = {str(Path(a)): RunFolder(Path(a)).require().policy() for a in args.agents}
    if not drivers and not agents:
        raise SystemExit("nothing drives: give --drivers or --agents")
    t0 = time.perf_counter()
    data = label_episodes(record_episodes(args.episodes, args.seed, drivers, agents=agents),
                          args.teacher)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_episodes(data, args.out)
    yes = collections.Counter(o for d in data for o in JUDGE_OBJECTIVES if d.verdicts.get(o))
    print(f"{len(data)} episodes in {time.perf_counter() - t0:.0f} s -> {args.out}; "
          f"Yes: {dict(yes)}")


if __name__ == "__main__":
    main()
