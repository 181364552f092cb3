name: student-start
title: 'Where the reward student starts: shipped pre-fit or fresh (bundled model,
  10 seeds)'
description: DQN on the combined reward from the bundled model with its defaults (the
  look-ahead-taught adapter, the conservative look-ahead prompt, the weights of configs/rewards.yml),
  its reward student started from the one shipped for that prompt or from scratch
  (the look-ahead driver pays until it has labels). Trained on EnvPool, evaluated
  on highway-env's highway-fast-v0.
seeds:
- 0
- 1
- 2
- 3
- 4
- 5
- 6
- 7
- 8
- 9
episodes: 50
eval_seed: 10000
cells:
- name: shipped
  label: the shipped pre-fit student, warm cache (the defaults grid's dqn-llm before
    the fresh default)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    reward:
      name: combined
    checkpoint_every: 0
    save_replay_buffer: false
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: shipped
    hyperparams: {}
  max_seeds: null
- name: shipped-cold-cache
  label: the shipped student, no decision cache (a new user's first run)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    reward:
      name: combined
    checkpoint_every: 0
    save_replay_buffer: false
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: shipped
      cache: false
    hyperparams: {}
  max_seeds: null
- name: fresh-cold-cache
  label: 'a fresh student, no decision cache: the look-ahead driver pays until it
    has labels'
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    reward:
      name: combined
    checkpoint_every: 0
    save_replay_buffer: false
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: fresh
      cache: false
    hyperparams: {}
  max_seeds: null
- name: ppo-shipped
  label: PPO, the shipped student (the defaults grid's ppo-llm before the fresh default)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: ppo
    sim: envpool
    eval_sim: highway-env
    reward:
      name: combined
    checkpoint_every: 0
    save_replay_buffer: false
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: shipped
    hyperparams: {}
  max_seeds: null
tables:
- title: Where the reward student starts
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - lane_changes_per_episode
  - mean_speed
  - mean_time_headway
  - rules_agreement
  - train_wall_s
figures:
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/student-start.yml
judges: null
reference: shipped
