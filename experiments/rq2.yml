# RQ2: which shaping wins? Defaults finish in minutes on the rules backend;
# real runs: --backend llama --timesteps 20000 (or more) --seeds 0-4.
name: rq2
title: "RQ2: which shaping wins?"
description: >
  DQN on the absolute LLM reward (1 for the LLM's answer), on the next-best reward (0.5 for
  its second answer) and on the combined sigmoid reward, whose LLM weight c is swept against
  the env weights a (speed) and b (collision), both 1.
seeds: [0, 1]
episodes: 50         # evaluation episodes per run (the paper's 5: --episodes 5)
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: next-best
defaults:
  env_id: highway-fast-v0
  sim: highway-env  # its released runs trained there; --sim envpool trains it in minutes
  timesteps: 1000
  llm: {backend: rules}
  algo: dqn
  checkpoint_every: 0
hyperparams: {}
cells:
  - name: absolute
    label: absolute
    reward: {name: absolute}
  - name: next-best
    label: next-best
    reward: {name: next-best}
  - name: combined-c{c}
    label: combined, c={c}
    reward: {name: combined, weights: {a: 1.0, b: 1.0, c: 1.0}}
    sweep:
      reward.weights.c: [0.5, 1.0, 2.0]
tables:
  - title: "RQ2a: absolute vs next-best vs combined"
    cells: [absolute, next-best, combined-c1]
    metrics: [mean_env_reward, collision_rate, mean_speed, lane_changes_per_episode,
              rules_agreement, last20_shaped_return]
  - title: "RQ2b: combined reward, LLM weight c against env weights a = b = 1"
    cells: ["combined-c*"]
    metrics: [mean_env_reward, collision_rate, mean_speed, lane_changes_per_episode,
              rules_agreement, last20_shaped_return]
figures: [learning_curves, eval_reward, behaviour, intervals]
