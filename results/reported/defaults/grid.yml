name: defaults
title: The default LLM-shaped agent against the env reward (10 seeds, trained on EnvPool)
description: 'DQN and PPO on the env reward against DQN and PPO on the combined reward
  from the bundled model with its shipped defaults: the look-ahead-taught adapter
  and its conservative prompt (student-lookahead-conservative), the reward student
  fitted for them, and the weights of configs/rewards.yml. Trained on EnvPool, evaluated
  on highway-env''s highway-fast-v0 with fixed held-out seeds.'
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
- name: ppo-env
  label: PPO, env reward
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: ppo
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
      prompt: student-lookahead-conservative
      student: fresh
      cache: false
    hyperparams: {}
  max_seeds: null
- name: ppo-llm
  label: PPO, combined reward, bundled model (the defaults)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: ppo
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
- title: 'The default LLM-shaped agent: trained on EnvPool, evaluated on highway-env'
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
source: /work/main/experiments/defaults.yml
judges: null
reference: dqn-env
