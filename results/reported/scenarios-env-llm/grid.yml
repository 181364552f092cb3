name: scenarios-env-llm
title: 'Scenarios: the env reward less a cost off the LLM''s answer'
description: DQN on each scenario's env reward less c = 0.5 for each step off the
  bundled model's answer (with the first round of the mix adapter, as the other scenario
  grids), against the env DQN, on merge-v0, roundabout-v0, exit-v0 and two-way-v0;
  trained and evaluated on highway-env with fixed held-out seeds, as the scenarios
  grid.
seeds:
- 0
- 1
- 2
- 3
- 4
episodes: 50
eval_seed: 10000
cells:
- name: merge-env
  label: 'merge: DQN, env reward'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: merge-v0
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
  reference: merge-env
- name: merge-env-llm-conservative
  label: 'merge: DQN, env reward less 0.5 off the answer, mix adapter, conservative
    style'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: merge-v0
    reward:
      name: env-llm
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: fresh
      cache: false
      options:
        adapter: highway-135m-mix-r1.gguf
    hyperparams: {}
  max_seeds: null
  reference: merge-env
- name: roundabout-env
  label: 'roundabout: DQN, env reward'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: roundabout-v0
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
  reference: roundabout-env
- name: roundabout-env-llm-conservative
  label: 'roundabout: DQN, env reward less 0.5 off the answer, mix adapter, conservative
    style'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: roundabout-v0
    reward:
      name: env-llm
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: fresh
      cache: false
      options:
        adapter: highway-135m-mix-r1.gguf
    hyperparams: {}
  max_seeds: null
  reference: roundabout-env
- name: exit-env
  label: 'exit: DQN, env reward'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: exit-v0
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
  reference: exit-env
- name: exit-env-llm-conservative
  label: 'exit: DQN, env reward less 0.5 off the answer, mix adapter, conservative
    style'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: exit-v0
    reward:
      name: env-llm
    llm:
      backend: llama
      prompt: student-lookahead-conservative
      student: fresh
      cache: false
      options:
        adapter: highway-135m-mix-r1.gguf
    hyperparams: {}
  max_seeds: null
  reference: exit-env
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
- name: two-way-env-llm-default
  label: 'two-way: DQN, env reward less 0.5 off the answer, mix adapter, default style'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: two-way-v0
    reward:
      name: env-llm
    llm:
      backend: llama
      prompt: student-lookahead-default
      student: fresh
      cache: false
      options:
        adapter: highway-135m-mix-r1.gguf
    hyperparams: {}
  max_seeds: null
  reference: two-way-env
tables:
- title: 'Scenarios, env reward less a cost off the answer: trained and evaluated
    on highway-env'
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
source: /work/main/experiments/scenarios-env-llm.yml
judges: null
reference: null
