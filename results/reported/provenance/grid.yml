name: provenance
title: 'Who pays the reward: the faithful default, its teacher and the former default
  (10 seeds)'
description: DQN on the combined reward from the bundled model with its shipped defaults
  (shipped reward student, no stand-in, faithful pace), from the look-ahead driver
  it was taught by (no model), and from the former default (untrained student, look-ahead
  twin as stand-in, budget pace), against DQN on the env reward. Trained on EnvPool,
  evaluated on highway-env's highway-fast-v0 with fixed held-out seeds; each run's
  summary says which source paid each step.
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
  reference: null
- name: dqn-llm
  label: 'DQN, combined reward, bundled model (the defaults: shipped student, faithful
    pace)'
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
  reference: null
- name: dqn-lookahead
  label: DQN, combined reward, the look-ahead teacher (no model)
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
      backend: lookahead
      prompt: student-lookahead-conservative
    hyperparams: {}
  max_seeds: null
  reference: null
- name: dqn-llm-former
  label: 'DQN, combined reward, bundled model (former default: fresh student, look-ahead
    stand-in, budget pace)'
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
      stand_in: twin
      pace: budget
      warmup_labels: 0
      cache: false
    hyperparams: {}
  max_seeds: null
  reference: null
tables:
- title: 'Who pays the reward: trained on EnvPool, evaluated on highway-env'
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
source: /work/main/experiments/provenance.yml
judges: null
reference: dqn-env
