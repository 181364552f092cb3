name: proxy
title: 'Proxy reward: DQN on the env reward against DQN on a judge''s episode verdict'
description: DQN on the env reward against DQN paid the conservative objective's episode
  verdict, by the rules judge (prompts/proxy/conservative/rule.yml) and by the bundled
  model taught to judge (its judge adapter, on the marked student-conservative prompt).
  The verdict is paid on the episode's last step with gamma 0.97 and 10-step returns
  (the defaults for a proxy DQN run). Every agent is evaluated on the unshaped env
  with fixed seeds, and the same evaluation episodes are judged by both judges.
seeds:
- 0
- 1
- 2
episodes: 40
eval_seed: 100
cells:
- name: dqn-env
  label: DQN, env reward
  config:
    env_id: highway-fast-v0
    timesteps: 5000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: env
    llm:
      backend: none
    hyperparams: {}
  max_seeds: null
- name: proxy-rules
  label: DQN, proxy reward (rules judge)
  config:
    env_id: highway-fast-v0
    timesteps: 5000
    algo: dqn
    checkpoint_every: 0
    reward:
      name: proxy
      objective: conservative
    llm:
      backend: rules
    hyperparams: {}
  max_seeds: null
- name: proxy-llama
  label: DQN, proxy reward (bundled judge)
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
source: /work/wt-c/experiments/proxy.yml
judges:
  objective: conservative
  by:
  - rules
  - llama
