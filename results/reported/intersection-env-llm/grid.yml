name: intersection-env-llm
title: 'Intersection: the env reward less a cost off the LLM''s answer'
description: DQN on the env reward less c = 0.5 (the shipped cost) or 1 for each step
  off the bundled model's answer (with the mix adapter, the aggressive look-ahead
  style), against the env DQN, on intersection-v0; trained and evaluated on highway-env
  with fixed held-out seeds, as the scenarios grid.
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
- name: intersection-env-llm-aggressive
  label: 'intersection: DQN, env reward less 0.5 off the answer, mix adapter, aggressive
    style'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: intersection-v0
    reward:
      name: env-llm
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
- name: intersection-env-llm-aggressive-c1
  label: 'intersection: DQN, env reward less 1 off the answer, mix adapter, aggressive
    style'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: intersection-v0
    reward:
      name: env-llm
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
tables:
- title: 'Intersection, env reward less a cost off the answer: trained and evaluated
    on highway-env'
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
source: /work/main/experiments/intersection-env-llm.yml
judges: null
reference: null
