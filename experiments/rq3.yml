# RQ3: does the prompt change behaviour? Defaults finish in minutes on the rules backend,
# whose style follows the variant; real runs: --backend llama --timesteps 20000 (or more).
name: rq3
title: "RQ3: does the prompt change behaviour?"
description: >
  DQN on the combined reward with one backend and each prompt variant. Compared on lane
  changes per episode, time headway (mean, and share of time under 1 s), speed, collisions
  and agreement with the rules ranking.
seeds: [0, 1]
episodes: 50         # evaluation episodes per run (the paper's 5: --episodes 5)
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: paper
defaults:
  env_id: highway-fast-v0
  sim: highway-env  # its released runs trained there; --sim envpool trains it in minutes
  timesteps: 1000
  llm: {backend: rules}
  algo: dqn
  reward: {name: combined}
  checkpoint_every: 0
hyperparams: {}
cells:
  - name: "{prompt}"
    label: "prompt {prompt}"
    sweep:
      llm.prompt: [paper, conservative, aggressive, refined]
tables:
  - title: "RQ3: does the prompt change behaviour?"
    metrics: [lane_changes_per_episode, mean_time_headway, share_headway_under_1s, mean_speed,
              collision_rate, rules_agreement, mean_env_reward]
figures: [learning_curves, eval_reward, behaviour, intervals]
