name: intersection-weights
title: 'Intersection: the combined reward at the paper''s weights'
description: DQN on the combined reward from the bundled model with the mix adapter
  at c = 1 (the paper's equal weights), prompted with the aggressive and the conservative
  look-ahead style, against the env DQN, on intersection-v0; trained and evaluated
  on highway-env with fixed held-out seeds, as the scenarios grid.
seeds:
- 0
- 1
- 2
- 3
- 4
episodes: 50
eval_seed: 10000
cells:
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
- name: intersection-llm-aggressive-c1
  label: 'intersection: DQN, combined at c = 1, mix adapter, aggressive style'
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
      weights:
        c: 1.0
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
- name: intersection-llm-c1
  label: 'intersection: DQN, combined at c = 1, mix adapter, conservative style'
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
      weights:
        c: 1.0
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: fresh
      cache: false
      options:
        adapter: highway-135m-mix.gguf
    hyperparams: {}
  max_seeds: null
  reference: intersection-env
tables:
- title: 'Intersection at the paper''s weights: trained and evaluated on highway-env'
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - success_rate
  - mean_speed
  - train_wall_s
figures:
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/intersection-weights.yml
judges: null
reference: null
