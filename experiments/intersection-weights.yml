# The combined reward's weights at the intersection, where neither teacher style moved the agent
# (scenarios grid, conservative: return IQM 0.75, 0.15x the env DQN's; scenario screens,
# aggressive: 0.75, 0.15x at 3 runs): the agent stands in 0.56-0.61 of its steps, because with c = 3
# sigmoid(a*v - b*collision + c*llm) pays an agreeing step 0.95-0.98 whatever the speed (v, 0 at
# 7 m/s and below, 1 from 9) and a disagreeing one 0.50-0.73, so speed moves the reward by 0.03
# where agreeing moves it by 0.45 (docs/results.md, "Why the intersection's agent waits"). At the
# paper's c = 1 the two weigh alike (0.73-0.88 against 0.50-0.73). The env cell is the scenarios
# grid's, setting for setting: copy its released runs in
# (results/reported/scenarios/cells/intersection-env__seed<n>) and the runner skips them.
name: intersection-weights
title: "Intersection: the combined reward at the paper's weights"
description: >
  DQN on the combined reward from the bundled model with the mix adapter at c = 1 (the paper's
  equal weights), prompted with the aggressive and the conservative look-ahead style, against the
  env DQN, on intersection-v0; trained and evaluated on highway-env with fixed held-out seeds, as
  the scenarios grid.
seeds: [0, 1, 2, 3, 4]
episodes: 50
eval_seed: 10000
defaults:
  timesteps: 20000
  algo: dqn
  sim: highway-env
  eval_sim: highway-env
  checkpoint_every: 0
  save_replay_buffer: false
hyperparams: {}
cells:
  - name: intersection-env
    reference: intersection-env
    label: "intersection: DQN, env reward"
    env_id: intersection-v0
    reward: {name: env}
    llm: {backend: none}
  - name: intersection-llm-aggressive-c1
    reference: intersection-env
    label: "intersection: DQN, combined at c = 1, mix adapter, aggressive style"
    env_id: intersection-v0
    reward: {name: combined, weights: {c: 1.0}}
    llm: {backend: llama, prompt: student-lookahead-aggressive, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: intersection-llm-c1
    reference: intersection-env
    label: "intersection: DQN, combined at c = 1, mix adapter, conservative style"
    env_id: intersection-v0
    reward: {name: combined, weights: {c: 1.0}}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
tables:
  - title: "Intersection at the paper's weights: trained and evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, success_rate, mean_speed, train_wall_s]
figures: [eval_reward, behaviour, intervals]
