name: two-way-weights
title: 'Two-way road: the combined reward at the paper''s weights'
description: DQN on the combined reward from the bundled model with the mix adapter
  at c = 1 (the paper's equal weights), prompted with the default look-ahead style,
  against the env DQN, on two-way-v0; trained and evaluated on highway-env with fixed
  held-out seeds, as the scenarios grid.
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
- name: two-way-llm-default-c1
  label: 'two-way: DQN, combined at c = 1, mix adapter, default style'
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
      weights:
        c: 1.0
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
tables:
- title: 'Two-way road at the paper''s weights: trained and evaluated on highway-env'
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - mean_speed
  - lane_changes_per_episode
  - train_wall_s
figures:
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/two-way-weights.yml
judges: null
reference: null
