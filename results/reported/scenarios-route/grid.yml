name: scenarios-route
title: 'Scenarios with a route: the shipped mix adapter''s reward against the env
  reward'
description: DQN on each scenario's env reward against DQN on the combined reward
  from the bundled model with the settled defaults, the route-aware mix adapter and
  its reward student, on merge-v0, roundabout-v0, exit-v0, intersection-v0 and two-way-v0;
  trained and evaluated on highway-env with fixed held-out seeds, the scenario's success
  beside collisions and return.
seeds:
- 0
- 1
- 2
- 3
- 4
episodes: 50
eval_seed: 10000
cells:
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
- name: roundabout-llm
  label: 'roundabout: DQN, combined, bundled model (route-aware mix adapter, its reward
    student)'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: roundabout-v0
    reward:
      name: combined
    llm:
      backend: llama
      prompt: adapter-lookahead-conservative
      cache: false
      options:
        adapter: highway-135m-mix.gguf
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
- name: exit-llm
  label: 'exit: DQN, combined, bundled model (route-aware mix adapter, its reward
    student)'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: exit-v0
    reward:
      name: combined
    llm:
      backend: llama
      prompt: adapter-lookahead-conservative
      cache: false
      options:
        adapter: highway-135m-mix.gguf
    hyperparams: {}
  max_seeds: null
  reference: exit-env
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
- name: intersection-llm
  label: 'intersection: DQN, combined, bundled model (route-aware mix adapter, its
    reward student)'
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
      prompt: adapter-lookahead-conservative
      cache: false
      options:
        adapter: highway-135m-mix.gguf
    hyperparams: {}
  max_seeds: null
  reference: intersection-env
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
- name: merge-llm
  label: 'merge: DQN, combined, bundled model (route-aware mix adapter, its reward
    student)'
  config:
    timesteps: 20000
    algo: dqn
    sim: highway-env
    eval_sim: highway-env
    checkpoint_every: 0
    save_replay_buffer: false
    env_id: merge-v0
    reward:
      name: combined
    llm:
      backend: llama
      prompt: adapter-lookahead-conservative
      cache: false
      options:
        adapter: highway-135m-mix.gguf
    hyperparams: {}
  max_seeds: null
  reference: merge-env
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
- name: two-way-llm
  label: 'two-way: DQN, combined, bundled model (route-aware mix adapter, its reward
    student)'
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
      prompt: adapter-lookahead-conservative
      cache: false
      options:
        adapter: highway-135m-mix.gguf
    hyperparams: {}
  max_seeds: null
  reference: two-way-env
tables:
- title: 'Scenarios with a route: trained and evaluated on highway-env'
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
source: /work/main/experiments/scenarios-route.yml
judges: null
reference: null
equivalence: null
