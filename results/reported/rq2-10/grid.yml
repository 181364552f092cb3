name: rq2-10
title: 'RQ2: which shaping wins? (bundled model, 10 seeds, trained on EnvPool)'
description: DQN on the absolute LLM reward (1 for the model's answer), on the next-best
  reward (0.5 for its second answer) and on the combined sigmoid reward with the LLM
  weight c swept against the env weights a (speed) and b (collision), both 1. The
  model, prompt and reward student are the defaults. Trained on EnvPool, evaluated
  on highway-env's highway-fast-v0.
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
- name: absolute
  label: absolute
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    llm:
      backend: llama
      prompt: student-lookahead-default
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: absolute
    hyperparams: {}
  max_seeds: null
- name: next-best
  label: next-best
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    llm:
      backend: llama
      prompt: student-lookahead-default
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: next-best
    hyperparams: {}
  max_seeds: null
- name: combined-c3
  label: 'combined, c=3 (the default: configs/rewards.yml)'
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    llm:
      backend: llama
      prompt: student-lookahead-default
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: combined
    hyperparams: {}
  max_seeds: null
- name: combined-c0.5
  label: combined, c=0.5
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    llm:
      backend: llama
      prompt: student-lookahead-default
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: combined
      weights:
        a: 1.0
        b: 1.0
        c: 0.5
    hyperparams: {}
  max_seeds: null
- name: combined-c1
  label: combined, c=1
  config:
    env_id: highway-fast-v0
    timesteps: 20000
    algo: dqn
    sim: envpool
    eval_sim: highway-env
    llm:
      backend: llama
      prompt: student-lookahead-default
    checkpoint_every: 0
    save_replay_buffer: false
    reward:
      name: combined
      weights:
        a: 1.0
        b: 1.0
        c: 1.0
    hyperparams: {}
  max_seeds: null
tables:
- title: 'RQ2a: absolute vs next-best vs combined (c = 1, the paper''s; c = 3, the
    default)'
  cells:
  - absolute
  - next-best
  - combined-c1
  - combined-c3
  metrics:
  - mean_env_reward
  - collision_rate
  - mean_speed
  - lane_changes_per_episode
  - rules_agreement
- title: 'RQ2b: combined reward, LLM weight c against env weights a = b = 1'
  cells:
  - combined-c*
  metrics:
  - mean_env_reward
  - collision_rate
  - mean_speed
  - lane_changes_per_episode
  - rules_agreement
figures:
- eval_reward
- behaviour
- intervals
video: false
source: /work/main/experiments/rq2-10.yml
judges: null
reference: combined-c3
