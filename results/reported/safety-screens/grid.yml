name: safety-screens
title: 'Safety screens: the levers of the LLM-shaped DQN, trained on EnvPool'
description: 'DQN and PPO on the env reward against DQN (and PPO) on the combined
  reward from the bundled model (amortized by its reward student): the default rules-taught
  adapter, the look-ahead- taught adapter with its look-ahead prompt, and the combined
  reward''s collision weight b and LLM weight c moved one at a time; the look-ahead
  backend itself (no model) as the teacher''s ceiling. Trained on EnvPool, evaluated
  on highway-env''s highway-fast-v0 with fixed held-out seeds.'
seeds:
- 0
- 1
- 2
- 3
- 4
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
  label: 'DQN, combined, bundled model (today''s default: rules-taught adapter)'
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
      prompt: student-default
    hyperparams: {}
  max_seeds: null
- name: dqn-llm-lookahead
  label: DQN, combined, bundled model with the look-ahead-taught adapter and prompt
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
      options:
        adapter: models/adapters/highway-135m-lookahead.gguf
    hyperparams: {}
  max_seeds: null
- name: dqn-lookahead
  label: 'DQN, combined, the look-ahead backend itself (no model: the teacher''s ceiling)'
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
- name: ppo-llm
  label: PPO, combined, bundled model (default adapter)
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
      prompt: student-default
    hyperparams: {}
  max_seeds: null
- name: dqn-llm-b4
  label: DQN, combined, bundled model, collision weight b=4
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
      weights:
        b: 4.0
    llm:
      backend: llama
      prompt: student-default
    hyperparams: {}
  max_seeds: null
- name: dqn-llm-c3
  label: DQN, combined, bundled model, LLM weight c=3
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
      weights:
        c: 3.0
    llm:
      backend: llama
      prompt: student-default
    hyperparams: {}
  max_seeds: null
- name: dqn-llm-lookahead-c3
  label: DQN, combined, bundled model with the look-ahead-taught adapter and prompt,
    LLM weight c=3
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
      weights:
        c: 3.0
    llm:
      backend: llama
      prompt: student-lookahead-default
      options:
        adapter: models/adapters/highway-135m-lookahead.gguf
    hyperparams: {}
  max_seeds: null
- name: dqn-llm-c5
  label: DQN, combined, bundled model, LLM weight c=5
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
      weights:
        c: 5.0
    llm:
      backend: llama
      prompt: student-default
    hyperparams: {}
  max_seeds: null
tables:
- title: 'Safety screens: trained on EnvPool, evaluated on highway-env'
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
source: experiments/safety-screens.yml
judges: null
reference: dqn-env
