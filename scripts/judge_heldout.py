"""The bundled judge on held-out episodes: drivers and seeds that its fine-tuning never saw.

    python scripts/judge_heldout.py --episodes 160 --agents results/rq1-llama-20k/cells/dqn-env__seed0 \
        --out results/reported/proxy/judge_heldout.json --fixture tests/data/judge_heldout.json

Episodes come from ``finetune.judge.HELD_OUT_DRIVERS`` (kinds and noise levels outside
``TRAIN_DRIVERS``) and from trained agents (``--agents RUN ...``), on seeds drawn from
``HELD_OUT_SEED``; the rules judge of each objective labels them. The judge with the shipped
judge adapter and the base model without it both answer every episode on the
``adapter-<objective>`` prompt (2 threads, no cache, so the latency is the model's).
``--fixture``: also write a small balanced set (``--fixture-per-verdict`` episodes per verdict
and objective) that the test suite judges again.
"""

from __future__ import annotations

import argparse
import json
import random
import time
from pathlib import Path

from offline_llmrl.finetune.judge import (
    HELD_OUT_DRIVERS,
    HELD_OUT_SEED,
    JUDGE_OBJECTIVES,
    JudgedEpisode,
    evaluate_judge,
    label_episodes,
    llama_judge,
    load_episodes,
    record_episodes,
    save_episodes,
)
from offline_llmrl.models import default_judge_adapter_path, default_model_path
from offline_llmrl.runs import RunFolder


def fixture(data: list[JudgedEpisode], per_verdict: int, seed: int) -> list[JudgedEpisode]:
    """Per objective, ``per_verdict`` episodes the teacher says Yes to and as many it says No
    to; one episode may serve both objectives."""
    rng = random.Random(seed)
    keep: dict[int, JudgedEpisode] = {}
    for name in JUDGE_OBJECTIVES:
        for yes in (True, False):
            idx = [i for i, d in enumerate(data) if d.verdicts[name] == yes]
            for i in rng.sample(idx, min(per_verdict, len(idx))):
                keep[i] = data[i]
    return [keep[i] for i in sorted(keep)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=160)
    ap.add_argument("--agents", nargs="*", default=[], help="trained run folders that drive too")
    ap.add_argument("--seed", type=int, default=HELD_OUT_SEED)
    ap.add_argument("--adapter", default=None, help="judge adapter (default: the shipped one)")
    ap.add_argument("--episodes-file", type=Path, nargs="+", default=None,
                    help="judge these recorded episodes (one or more files) instead of recording")
    ap.add_argument("--out", type=Path, default=None, help="write the report here too")
    ap.add_argument("--fixture", type=Path, default=None)
    ap.add_argument("--fixture-per-verdict", type=int, default=8)
    ap.add_argument("--no-base", action="store_true", help="skip the base model's figures")
    args = ap.parse_args()

    t0 = time.perf_counter()
    if args.episodes_file:
        data = [d for f in args.episodes_file for d in load_episodes(f)]
    else:
        agents = {Path(a).name: RunFolder(Path(a)).require().policy() for a in args.agents}
        recorded = record_episodes(args.episodes, args.seed, HELD_OUT_DRIVERS, agents=agents)
        data = label_episodes(recorded)
    record_s = time.perf_counter() - t0
    adapter = args.adapter or default_judge_adapter_path()
    if adapter is None:
        raise SystemExit("no judge adapter shipped here; pass --adapter FILE")
    model = default_model_path()
    report = {"episodes": len(data), "seed": args.seed, "drivers": list(HELD_OUT_DRIVERS),
              "agents": args.agents, "episodes_files": [str(f) for f in args.episodes_file or []],
              "record_s": round(record_s, 1), "adapter": str(adapter),
              "tuned": evaluate_judge(data, llama_judge(model, adapter))}
    if not args.no_base:
        report["base"] = evaluate_judge(data, llama_judge(model, "none"))
    if args.fixture:
        save_episodes(fixture(data, args.fixture_per_verdict, args.seed), args.fixture)
        report["fixture"] = str(args.fixture)
    text = json.dumps(report, indent=1)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
