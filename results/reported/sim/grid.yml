name: sim
title: 'Simulators: training on EnvPool against highway-env, evaluated on highway-env'
description: The env DQN and the combined-reward DQN on the bundled model with the
  look-ahead prompt student-lookahead-default (amortized by its pre-fit reward student),
  each trained 20k steps on highway-env's highway-fast-v0 and on EnvPool's C++ port
  of it, all evaluated on highway-env's highway-fast-v0 with fixed held-out seeds.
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
- name: env-highway-env
  label: DQN, env reward, trained on highway-env
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    save_replay_buffer: false
    eval_sim: highway-env
    sim: highway-env
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
  reference: null
- name: env-envpool
  label: DQN, env reward, trained on EnvPool
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    save_replay_buffer: false
    eval_sim: highway-env
    sim: envpool
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
  reference: null
- name: llm-highway-env
  label: DQN, combined reward (bundled model), trained on highway-env
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    save_replay_buffer: false
    eval_sim: highway-env
    sim: highway-env
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-lookahead-default
      student: shipped
      stand_in: twin
      pace: budget
      warmup_labels: 0
    hyperparams: {}
  max_seeds: null
  reference: null
- name: llm-envpool
  label: DQN, combined reward (bundled model), trained on EnvPool
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    save_replay_buffer: false
    eval_sim: highway-env
    sim: envpool
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-lookahead-default
      student: shipped
      stand_in: twin
      pace: budget
      warmup_labels: 0
    hyperparams: {}
  max_seeds: null
  reference: null
tables:
- title: Training sim against evaluation on highway-env
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - mean_speed
  - lane_changes_per_episode
  - rules_agreement
  - train_wall_s
figures:
- eval_reward
- intervals
video: false
source: /work/main/experiments/sim.yml
judges: null
reference: env-highway-env
equivalence:
  confidence: 0.9
  margins:
    return_iqm: 1.0
    collision_rate: 0.1
  pairs:
  - - env-envpool
    - env-highway-env
  - - llm-envpool
    - llm-highway-env
  min_runs: 10
