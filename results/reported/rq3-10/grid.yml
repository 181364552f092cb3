name: rq3-10
title: 'RQ3: does the prompt change behaviour? (bundled model, 10 seeds, trained on
  EnvPool)'
description: DQN on the combined reward from the bundled model with each of the look-ahead
  prompts its default adapter learned (default, conservative, aggressive). Compared
  on lane changes per episode, time headway (mean, and share of time under 1 s), speed,
  collisions, agreement with the rules ranking and the env reward. Trained on EnvPool,
  evaluated on highway-env.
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
- name: student-lookahead-default
  label: prompt student-lookahead-default
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    llm:
      backend: llama
      prompt: student-lookahead-default
    reward:
      name: combined
    checkpoint_every: 0
    save_replay_buffer: false
    hyperparams: {}
  max_seeds: null
- name: student-lookahead-conservative
  label: prompt student-lookahead-conservative
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    llm:
      backend: llama
      prompt: student-lookahead-conservative
    reward:
      name: combined
    checkpoint_every: 0
    save_replay_buffer: false
    hyperparams: {}
  max_seeds: null
- name: student-lookahead-aggressive
  label: prompt student-lookahead-aggressive
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    llm:
      backend: llama
      prompt: student-lookahead-aggressive
    reward:
      name: combined
    checkpoint_every: 0
    save_replay_buffer: false
    hyperparams: {}
  max_seeds: null
tables:
- title: 'RQ3 on the bundled model: does the prompt change behaviour?'
  cells:
  - '*'
  metrics:
  - lane_changes_per_episode
  - mean_time_headway
  - share_headway_under_1s
  - mean_speed
  - collision_rate
  - rules_agreement
  - mean_env_reward
figures:
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/rq3-10.yml
judges: null
reference: student-lookahead-default
