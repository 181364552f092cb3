name: conservative-heldout
title: The conservative prompt on held-out training seeds (10-19, trained on EnvPool)
description: DQN on the combined reward from the bundled model with the look-ahead
  conservative prompt (rq3-10's student-lookahead-conservative cell, setting for setting)
  against DQN on the env reward (the defaults grid's dqn-env), both on training seeds
  10-19, which no other grid trained. Trained on EnvPool, evaluated on highway-env's
  highway-fast-v0.
seeds:
- 10
- 11
- 12
- 13
- 14
- 15
- 16
- 17
- 18
- 19
episodes: 50
eval_seed: 10000
cells:
- name: dqn-env
  label: DQN, env reward
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
- name: dqn-llm-conservative
  label: DQN, combined reward, bundled model, look-ahead conservative prompt
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-lookahead-conservative
    hyperparams: {}
  max_seeds: null
- name: dqn-llm-shipped
  label: 'DQN, the defaults on a fresh set-up: the shipped reward student, no decision
    cache'
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      cache: false
    hyperparams: {}
  max_seeds: null
- name: dqn-llm-fresh
  label: DQN, the defaults with a fresh reward student, no decision cache
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: fresh
      cache: false
    hyperparams: {}
  max_seeds: null
tables:
- title: The conservative prompt on held-out training seeds
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - lane_changes_per_episode
  - mean_speed
  - mean_time_headway
  - rules_agreement
figures:
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/conservative-heldout.yml
judges: null
reference: dqn-env
