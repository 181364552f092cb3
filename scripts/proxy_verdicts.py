"""How often the rules judge says Yes: a random policy, a DQN on env reward, a DQN on proxy reward.

    python scripts/proxy_verdicts.py --timesteps 2000 --episodes 40

Both DQNs use the same hyperparameters (configs/dqn.yml) and seed; every policy is judged on the
same seeded evaluation episodes. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import collections
import json
import random
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from offline_llmrl.config import TrainConfig
from offline_llmrl.env import make_raw_env
from offline_llmrl.evaluation import judge_run, rollout_verdicts, yes_rate
from offline_llmrl.rewards.judges import RulesJudge
from offline_llmrl.rewards.objectives import Objective
from offline_llmrl.rewards.proxy import ProxyRewardWrapper
from offline_llmrl.training import train

REASONS = ("collision", "headway", "lane changes", "mean speed")


def summarise(verdicts: list[dict[str, Any]], wall_s: float) -> dict[str, Any]:
    broken: collections.Counter[str] = collections.Counter()
    for v in verdicts:
        for reason in REASONS:
            broken[reason] += reason in v["raw"]
    n = len(verdicts)
    return {
        "episodes": n,
        "steps": sum(v["length"] for v in verdicts),
        "yes_rate": round(yes_rate(verdicts), 4),
        "collision_rate": round(sum(v["collision"] for v in verdicts) / n, 4),
        "mean_env_return": round(sum(v["env_return"] for v in verdicts) / n, 4),
        "mean_length": round(sum(v["length"] for v in verdicts) / n, 2),
        "share_of_episodes_breaking": {k: round(broken[k] / n, 4) for k in REASONS},
        "wall_s": round(wall_s, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=2000, help="training steps of each DQN")
    ap.add_argument("--episodes", type=int, default=40, help="judged episodes per policy")
    ap.add_argument("--objective", default="conservative")
    ap.add_argument("--env", default="highway-fast-v0")
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    ap.add_argument("--eval-seed", type=int, default=1000, help="seed of the first judged episode")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--out", type=Path, default=None, help="keep the run folders here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    objective = Objective.load(args.objective)
    assert objective.rule is not None, f"objective {args.objective!r} has no rule.yml"
    result: dict[str, Any] = {"objective": objective.name, "env": args.env,
                              "train_timesteps": args.timesteps, "eval_seed": args.eval_seed,
                              "rule": asdict(objective.rule), "policies": {}}

    t0 = time.perf_counter()
    env = ProxyRewardWrapper(make_raw_env(args.env), RulesJudge(objective.rule, objective.name),
                             objective)
    rng = random.Random(args.seed)
    verdicts = rollout_verdicts(lambda _obs: rng.randrange(5), env, args.episodes, args.eval_seed)
    env.close()
    result["policies"]["random"] = summarise(verdicts, time.perf_counter() - t0)

    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        for name, reward, backend in (("dqn_env_reward", "env", "none"),
                                      ("dqn_proxy_reward", "proxy", "rules")):
            t0 = time.perf_counter()
            cfg = TrainConfig.from_dict({
                "env_id": args.env, "algo": "dqn", "timesteps": args.timesteps, "seed": args.seed,
                "checkpoint_every": 0, "progress_bar": False,
                "reward": {"name": reward, "objective": args.objective}, "llm": {"backend": backend}})
            run = root / name
            summary = train(cfg, run, argv=["scripts/proxy_verdicts.py"])
            train_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            verdicts = judge_run(run, args.episodes, args.eval_seed, backend="rules",
                                 objective=args.objective)
            row = summarise(verdicts, time.perf_counter() - t0)
            row["train_wall_s"] = round(train_s, 1)
            row["train_episodes"] = summary["episodes"]
            result["policies"][name] = row
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
