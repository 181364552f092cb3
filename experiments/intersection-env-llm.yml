# The intersection on the env's own reward less a cost for each step off the LLM's answer
# (reward env-llm, c = 0.5 from configs/rewards.yml). The combined reward lost the intersection's
# return at c = 3 and c = 1 (0.15x, 0.40x at one run): every one of its steps is paid
# sigmoid(...) > 0, so an episode pays more the longer it lasts, and intersection-v0 ends the
# episode on arrival; the agent learned to wait (docs/results.md, "Why the intersection's agent
# waits"). env-llm keeps the env's arrival bonus and crash penalty and never pays more than the
# env reward. At c = 0.5 the agent's agreement with its teacher stayed at chance in training; the
# c = 1 cell makes a step off the answer cost what a step at top speed pays. The env cell is the scenarios grid's, setting for setting: copy its released runs in
# (results/reported/scenarios/cells/intersection-env__seed<n>) and the runner skips them.
name: intersection-env-llm
title: "Intersection: the env reward less a cost off the LLM's answer"
description: >
  DQN on the env reward less c = 0.5 (the shipped cost) or 1 for each step off the bundled
  model's answer (with the mix adapter, the aggressive look-ahead style), against the env DQN,
  on intersection-v0; trained and evaluated on highway-env with fixed held-out seeds, as the
  scenarios grid.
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
  - name: intersection-env-llm-aggressive
    reference: intersection-env
    label: "intersection: DQN, env reward less 0.5 off the answer, mix adapter, aggressive style"
    env_id: intersection-v0
    reward: {name: env-llm}
    llm: {backend: llama, prompt: student-lookahead-aggressive, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: intersection-env-llm-aggressive-c1
    reference: intersection-env
    label: "intersection: DQN, env reward less 1 off the answer, mix adapter, aggressive style"
    env_id: intersection-v0
    reward: {name: env-llm, weights: {c: 1.0}}
    llm: {backend: llama, prompt: student-lookahead-aggressive, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
tables:
  - title: "Intersection, env reward less a cost off the answer: trained and evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, success_rate, mean_speed, train_wall_s]
figures: [eval_reward, behaviour, intervals]
