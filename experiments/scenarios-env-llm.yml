# The env's own reward less a cost for each step off the LLM's answer (reward env-llm, c = 0.5
# from configs/rewards.yml) on the four scenarios besides the intersection, which has its own
# grid (intersection-env-llm.yml). There env-llm met the target where the combined reward lost
# the return; here the combined reward met it on merge, roundabout and exit at c = 3 and on two-way
# at c = 1 only. This grid asks whether one reward serves every scenario. Each LLM cell is the
# scenarios grid's but for the reward, with the style the scenario was screened on (conservative,
# and the default style on two-way: docs/results.md). The env cells are the scenarios grid's,
# setting for setting: copy its released runs in (results/reported/scenarios/cells/<s>-env__seed<n>)
# and the runner skips them.
name: scenarios-env-llm
title: "Scenarios: the env reward less a cost off the LLM's answer"
description: >
  DQN on each scenario's env reward less c = 0.5 for each step off the bundled model's answer
  (with the first round of the mix adapter, as the other scenario grids), against the env DQN, on merge-v0, roundabout-v0, exit-v0 and
  two-way-v0; trained and evaluated on highway-env with fixed held-out seeds, as the scenarios
  grid.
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
  - name: merge-env
    reference: merge-env
    label: "merge: DQN, env reward"
    env_id: merge-v0
    reward: {name: env}
    llm: {backend: none}
  - name: merge-env-llm-conservative
    reference: merge-env
    label: "merge: DQN, env reward less 0.5 off the answer, mix adapter, conservative style"
    env_id: merge-v0
    reward: {name: env-llm}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: roundabout-env
    reference: roundabout-env
    label: "roundabout: DQN, env reward"
    env_id: roundabout-v0
    reward: {name: env}
    llm: {backend: none}
  - name: roundabout-env-llm-conservative
    reference: roundabout-env
    label: "roundabout: DQN, env reward less 0.5 off the answer, mix adapter, conservative style"
    env_id: roundabout-v0
    reward: {name: env-llm}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: exit-env
    reference: exit-env
    label: "exit: DQN, env reward"
    env_id: exit-v0
    reward: {name: env}
    llm: {backend: none}
  - name: exit-env-llm-conservative
    reference: exit-env
    label: "exit: DQN, env reward less 0.5 off the answer, mix adapter, conservative style"
    env_id: exit-v0
    reward: {name: env-llm}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: two-way-env
    reference: two-way-env
    label: "two-way: DQN, env reward"
    env_id: two-way-v0
    reward: {name: env}
    llm: {backend: none}
  - name: two-way-env-llm-default
    reference: two-way-env
    label: "two-way: DQN, env reward less 0.5 off the answer, mix adapter, default style"
    env_id: two-way-v0
    reward: {name: env-llm}
    llm: {backend: llama, prompt: student-lookahead-default, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
tables:
  - title: "Scenarios, env reward less a cost off the answer: trained and evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, success_rate, lane_changes_per_episode,
              mean_speed, train_wall_s]
figures: [eval_reward, behaviour, intervals]
