name: cold-start
title: 'Cold start: what an untrained reward student''s steps are paid'
description: 'DQN on the combined reward from the bundled model (amortized, budget
  0.05), starting from an untrained reward student: while it has fewer than 32 labels
  a step is paid the rules driver''s answer for the prompt (cold rules) or the env
  reward alone (cold none).'
seeds:
- 0
- 1
episodes: 50
eval_seed: 10000
cells:
- name: cold-rules
  label: cold start paid the rules twin
  config:
    env_id: highway-fast-v0
    timesteps: 2000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-default
      student: fresh
      cold: rules
    hyperparams: {}
    save_replay_buffer: false
  max_seeds: null
- name: cold-none
  label: cold start paid no LLM term
  config:
    env_id: highway-fast-v0
    timesteps: 2000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: combined
    llm:
      backend: llama
      prompt: student-default
      student: fresh
      cold: none
    hyperparams: {}
    save_replay_buffer: false
  max_seeds: null
tables:
- title: 'Cold start: rules twin against no LLM term (2k steps)'
  cells:
  - '*'
  metrics:
  - mean_env_reward
  - collision_rate
  - lane_changes_per_episode
  - mean_speed
  - rules_agreement
  - last20_shaped_return
figures:
- eval_reward
- intervals
video: false
source: experiments/cold-start.yml
judges: null
reference: cold-rules
