name: scenario-screens
title: 'Scenario screens: another look-ahead style where the conservative one lost
  return'
description: DQN on the combined reward from the bundled model with the mix adapter,
  prompted with the default look-ahead style on two-way-v0 and the aggressive one
  on intersection-v0, against the env DQN; trained and evaluated on highway-env with
  fixed held-out seeds, as the scenarios grid.
seeds:
- 0
- 1
- 2
- 3
- 4
episodes: 50
eval_seed: 10000
cells:
- name: two-way-env
  label: 'two-way: DQN, env reward'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: two-way-v0
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
  reference: two-way-env
- name: two-way-llm-default
  label: 'two-way: DQN, combined, mix adapter, default style'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: two-way-v0
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-lookahead-default
      student: fresh
      cache: false
      options:
        adapter: highway-135m-mix.gguf
    hyperparams: {}
  max_seeds: null
  reference: two-way-env
- name: intersection-env
  label: 'intersection: DQN, env reward'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: intersection-v0
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
  reference: intersection-env
- name: intersection-llm-aggressive
  label: 'intersection: DQN, combined, mix adapter, aggressive style'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: intersection-v0
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-lookahead-aggressive
      student: fresh
      cache: false
      options:
        adapter: highway-135m-mix.gguf
    hyperparams: {}
  max_seeds: null
  reference: intersection-env
tables:
- title: 'Scenario screens: trained and evaluated on highway-env'
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - success_rate
  - lane_changes_per_episode
  - mean_speed
  - train_wall_s
figures:
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/scenario-screens.yml
judges: null
reference: null
