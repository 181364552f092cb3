name: headline
title: 'The headline: the defaults on seeds no choice touched (30-39)'
description: DQN and PPO on the env reward, DQN on the combined reward from the bundled
  model with its settled defaults (shipped reward student, no stand-in, faithful pace),
  and DQN on the same reward from the look-ahead driver the model was taught by. Training
  seeds 30-39, used by no screen and no choice; trained on EnvPool, evaluated on highway-env's
  highway-fast-v0 with fixed held-out episode seeds.
seeds:
- 30
- 31
- 32
- 33
- 34
- 35
- 36
- 37
- 38
- 39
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
  reference: null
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
tables:
- title: 'The headline: trained on EnvPool (seeds 30-39), evaluated on highway-env'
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
source: /work/main/experiments/headline.yml
judges: null
reference: dqn-env
