name: rq1
title: 'RQ1: does LLM reward help?'
description: DQN and PPO trained on the env reward against DQN trained on the combined
  (sigmoid) reward with the LLM term. Every agent is evaluated on the unshaped env
  with fixed seeds.
seeds:
- 0
- 1
- 2
- 3
- 4
episodes: 50
eval_seed: 10000
cells:
- name: dqn-env
  label: DQN, env reward
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    llm:
      backend: none
    checkpoint_every: 0
    algo: dqn
    reward:
      name: env
    hyperparams: {}
    save_replay_buffer: false
  max_seeds: null
- name: ppo-env
  label: PPO, env reward
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    llm:
      backend: none
    checkpoint_every: 0
    algo: ppo
    reward:
      name: env
    hyperparams: {}
    save_replay_buffer: false
  max_seeds: null
- name: dqn-llm
  label: DQN, combined LLM reward
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    llm:
      backend: llama
      prompt: student-default
    checkpoint_every: 0
    algo: dqn
    reward:
      name: combined
    hyperparams: {}
    save_replay_buffer: false
  max_seeds: null
tables:
- title: 'RQ1: does LLM reward help?'
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - mean_speed
  - lane_changes_per_episode
  - mean_time_headway
  - rules_agreement
  - last20_env_return
  - last20_shaped_return
figures:
- learning_curves
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/rq1.yml
judges: null
reference: dqn-env
