name: proxy-sync
title: Proxy reward, bundled judge answering before the next episode starts
description: 'The proxy grid''s bundled-judge cell with the judge on the critical
  path (llm.overlap false): each verdict is paid before the next episode starts, as
  the rules judge''s is.'
seeds:
- 0
- 1
- 2
episodes: 40
eval_seed: 100
cells:
- name: proxy-llama-sync
  label: DQN, proxy reward (bundled judge, no worker)
  config:
    env_id: highway-fast-v0
    timesteps: 5000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: proxy
      objective: conservative
    llm:
      backend: llama
      overlap: false
    hyperparams: {}
  max_seeds: null
tables:
- title: Judged on the same evaluation episodes (conservative objective)
  cells:
  - '*'
  metrics:
  - yes_rate_rules
  - yes_rate_llama
  - collision_rate
  - lane_changes_per_min
  - mean_time_headway
  - mean_speed
  - mean_env_reward
figures:
- learning_curves
- eval_reward
video: false
source: /tmp/j/proxy-sync.yml
judges:
  objective: conservative
  by:
  - rules
  - llama
