"""Where the proxy verdict is paid, measured: DQN on the rules judge's verdict under each credit.

    python scripts/proxy_credit.py --timesteps 5000 --seeds 0 1 2 --episodes 40 \
        --out results/proxy-credit

Options (each a DQN with configs/dqn.yml, the same seed, the conservative objective):
  last        the verdict on the episode's last step (the paper's way), gamma 0.8
  last-g097   the same with gamma 0.97, fit for a 30-step episode (0.97^29 = 0.41)
  last-env0.1 the verdict on the last step plus 0.1 x the env reward every step
  last-env1   the same with the env reward at full weight
  spread      every step of the episode paid the verdict, written back into the replay buffer
  spread-env1 spread, plus the env reward every step (--env-weight 1)
  spread-g097 spread with gamma 0.97
  g097-n5     last-g097 with 5-step returns (SB3's NStepReplayBuffer, which reads the rewards when
              it samples, so a verdict written back late is in every return that spans it)
  g097-n10    the same with 10-step returns: the default of a proxy DQN run (configs/dqn.yml)
  g097-n20    20-step returns (most of a 30-step episode)
  g097-n10-x03  10-step returns, exploration over 30 % of the run instead of 70 %
  env         the env reward alone (the reference)
Every agent is judged by the rules judge on the same held-out episodes (seeds from
--eval-seed). A finished run folder is kept and only judged again. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import torch

from offline_llmrl.config import TrainConfig
from offline_llmrl.evaluation import judge_run, yes_rate
from offline_llmrl.runs import RunFolder
from offline_llmrl.training import train

# configs/dqn.yml's gamma, and its proxy entry's; one-step returns unless an option says so
G08, G097 = {"gamma": 0.8, "n_steps": 1}, {"gamma": 0.97, "n_steps": 1}
OPTIONS: dict[str, dict[str, Any]] = {
    "last": {"reward": {"credit": "last"}, "hyperparams": G08},
    "last-g097": {"reward": {"credit": "last"}, "hyperparams": G097},
    "last-env0.1": {"reward": {"credit": "last", "proxy_weights": {"env": 0.1}},
                    "hyperparams": G08},
    "last-env1": {"reward": {"credit": "last", "proxy_weights": {"env": 1.0}}, "hyperparams": G08},
    "spread": {"reward": {"credit": "spread"}, "hyperparams": G08},
    "spread-env1": {"reward": {"credit": "spread", "proxy_weights": {"env": 1.0}},
                    "hyperparams": G08},
    "spread-g097": {"reward": {"credit": "spread"}, "hyperparams": G097},
    "g097-n5": {"reward": {"credit": "last"}, "hyperparams": {**G097, "n_steps": 5}},
    "g097-n10": {"reward": {"credit": "last"}, "hyperparams": {**G097, "n_steps": 10}},
    "g097-n20": {"reward": {"credit": "last"}, "hyperparams": {**G097, "n_steps": 20}},
    "g097-n10-x03": {"reward": {"credit": "last"},
                     "hyperparams": {**G097, "n_steps": 10, "exploration_fraction": 0.3}},
    "env": {"reward": {"name": "env"}, "llm": {"backend": "none"}},
}


def config(option: str, timesteps: int, seed: int, objective: str) -> TrainConfig:
    spec = OPTIONS[option]
    reward = {"name": "proxy", "objective": objective, **spec.get("reward", {})}
    return TrainConfig.from_dict({
        "algo": "dqn", "timesteps": timesteps, "seed": seed, "checkpoint_every": 0,
        "progress_bar": False, "reward": reward, "llm": spec.get("llm", {"backend": "rules"}),
        "hyperparams": spec.get("hyperparams", {})})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=5000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--options", nargs="+", default=list(OPTIONS), choices=list(OPTIONS))
    ap.add_argument("--episodes", type=int, default=20, help="judged episodes per agent")
    ap.add_argument("--eval-seed", type=int, default=1000)
    ap.add_argument("--objective", default="conservative")
    ap.add_argument("--out", type=Path, default=Path("results/proxy-credit"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    for option in args.options:
        for seed in args.seeds:
            run = args.out / f"{option}__seed{seed}"
            t0 = time.perf_counter()
            if not RunFolder(run).is_finished() and not (run / "summary.json").is_file():
                train(config(option, args.timesteps, seed, args.objective), run,
                      argv=["scripts/proxy_credit.py"])
            train_s = time.perf_counter() - t0
            verdicts = judge_run(run, args.episodes, args.eval_seed, backend="rules",
                                 objective=args.objective)
            n = len(verdicts)
            rows.append({
                "option": option, "seed": seed, "yes_rate": round(yes_rate(verdicts), 4),
                "collision_rate": round(sum(v["collision"] for v in verdicts) / n, 4),
                "mean_length": round(sum(v["length"] for v in verdicts) / n, 2),
                "mean_env_return": round(sum(v["env_return"] for v in verdicts) / n, 3),
                "train_wall_s": round(train_s, 1)})
            print(json.dumps(rows[-1]), flush=True)
    means = {}
    for option in args.options:
        mine = [r for r in rows if r["option"] == option]
        means[option] = {k: round(sum(r[k] for r in mine) / len(mine), 4)
                         for k in ("yes_rate", "collision_rate", "mean_length", "mean_env_return")}
    print(json.dumps({"timesteps": args.timesteps, "seeds": args.seeds, "episodes": args.episodes,
                      "eval_seed": args.eval_seed, "objective": args.objective, "runs": rows,
                      "means": means}, indent=1))


if __name__ == "__main__":
    main()
