name: safety-10
title: 'Safety: shaped rewards against the env reward (10 seeds, trained on EnvPool)'
description: DQN on the env reward against DQN on the combined reward (the default
  weights) from the rules backend, the look-ahead backend and the bundled model with
  its shipped defaults (the look-ahead-taught adapter, its prompt and pre-fit reward
  student). Trained on EnvPool, evaluated on highway-env's highway-fast-v0 with fixed
  held-out seeds.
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
- name: dqn-rules
  label: DQN, combined reward, rules backend (current headway)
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
      backend: rules
    hyperparams: {}
  max_seeds: null
- name: dqn-lookahead
  label: DQN, combined reward, look-ahead backend (the model's teacher)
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
    hyperparams: {}
  max_seeds: null
- name: dqn-llm
  label: DQN, combined reward, bundled model (the defaults)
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
      prompt: student-lookahead-default
    hyperparams: {}
  max_seeds: null
tables:
- title: 'Safety: shaped rewards against the env reward, trained on EnvPool'
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - lane_changes_per_episode
  - mean_speed
  - mean_time_headway
  - share_headway_under_1s
  - rules_agreement
  - train_wall_s
figures:
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/safety-10.yml
judges: null
reference: dqn-env
