name: safety
title: 'Safety: shaped rewards against the env reward at 20k steps'
description: DQN on the env reward against DQN on shaped rewards from the rules backend
  (the current headway only) and the look-ahead backend (each action projected a few
  seconds ahead), with the bundled model re-taught by the look-ahead (student-lookahead
  prompt, its own adapter), and screening cells (first seed only) that move the combined
  reward's collision weight b and LLM weight c one at a time. Every agent is evaluated
  on the unshaped env with fixed seeds.
seeds:
- 0
- 1
- 2
episodes: 5
eval_seed: 100
cells:
- name: dqn-env
  label: DQN, env reward
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
- name: combined-rules
  label: combined, rules (a=b=c=1, the paper's weights)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: combined
    llm:
      backend: rules
    hyperparams: {}
  max_seeds: null
- name: combined-lookahead
  label: combined, look-ahead (a=b=c=1)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: combined
    llm:
      backend: lookahead
    hyperparams: {}
  max_seeds: null
- name: llama-lookahead
  label: combined, bundled model re-taught by the look-ahead (amortized, a=b=c=1)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-lookahead-default
      options:
        adapter: models/adapters/highway-135m-lookahead.gguf
    hyperparams: {}
  max_seeds: null
- name: combined-lookahead-b4
  label: combined, look-ahead, collision weight b=4 (screen, 1 seed)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: combined
      weights:
        b: 4.0
    llm:
      backend: lookahead
    hyperparams: {}
  max_seeds: 1
- name: combined-lookahead-c3
  label: combined, look-ahead, LLM weight c=3 (screen, 1 seed)
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: combined
      weights:
        c: 3.0
    llm:
      backend: lookahead
    hyperparams: {}
  max_seeds: 1
tables:
- title: 'Safety: shaped rewards against the env reward'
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
- learning_curves
- eval_reward
- behaviour
video: false
source: /work/gridwt2/experiments/safety.yml
