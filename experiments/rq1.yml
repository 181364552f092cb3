# RQ1: does the LLM-shaped reward help? Defaults finish in minutes on the rules backend;
# real runs: --backend llama --timesteps 20000 (or more) --seeds 0-4.
name: rq1
title: "RQ1: does LLM reward help?"
description: >
  DQN and PPO trained on the env reward against DQN trained on the combined (sigmoid) reward
  with the LLM term. Every agent is evaluated on the unshaped env with fixed seeds.
seeds: [0, 1, 2]
episodes: 50         # evaluation episodes per run (the paper's 5: --episodes 5)
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: dqn-env
defaults:
  env_id: highway-fast-v0
  sim: highway-env  # its released runs trained there; --sim envpool trains it in minutes
  timesteps: 1000
  llm: {backend: rules}  # --backend replaces it in the cells that use an LLM
  checkpoint_every: 0
hyperparams: {}      # SB3 overrides; keys dqn: / ppo: apply to one algo only
cells:
  - name: dqn-env
    label: DQN, env reward
    algo: dqn
    reward: {name: env}
    llm: {backend: none}
  - name: ppo-env
    label: PPO, env reward
    algo: ppo
    reward: {name: env}
    llm: {backend: none}
  - name: dqn-llm
    label: DQN, combined LLM reward
    algo: dqn
    reward: {name: combined}
tables:
  - title: "RQ1: does LLM reward help?"
    metrics: [mean_env_reward, collision_rate, mean_speed, lane_changes_per_episode,
              mean_time_headway, rules_agreement, last20_env_return, last20_shaped_return]
figures: [learning_curves, eval_reward, behaviour, intervals]
