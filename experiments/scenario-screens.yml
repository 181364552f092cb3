# The scenarios grid's LLM cells where they missed the return target (two-way-v0 0.77x and
# intersection-v0 0.15x the env DQN's), read with the default look-ahead style instead of the
# conservative one: on 30 seeded intersection episodes that teacher, as the mix adapter learned
# it, crossed in 11 against 5 at 5.0 against 4.0 m/s (scripts/teacher_drive.py before the
# junction fixes of docs/safety.md). The env cells are the scenarios grid's, setting
# for setting: copy its finished runs in (results/scenarios/cells/<cell>__seed<n>) and the runner
# skips them as this grid's.
name: scenario-screens
title: "Scenario screens: the default look-ahead style where the conservative one lost return"
description: >
  DQN on the combined reward from the bundled model with the mix adapter, prompted with the
  default look-ahead style, against the env DQN, on two-way-v0 and intersection-v0; trained and
  evaluated on highway-env with fixed held-out seeds, as the scenarios grid.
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
  - name: two-way-env
    reference: two-way-env
    label: "two-way: DQN, env reward"
    env_id: two-way-v0
    reward: {name: env}
    llm: {backend: none}
  - name: two-way-llm-default
    reference: two-way-env
    label: "two-way: DQN, combined, mix adapter, default style"
    env_id: two-way-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-default, student: fresh, cache: false,
          options: {adapter: highway-135m-mix.gguf}}
  - name: intersection-env
    reference: intersection-env
    label: "intersection: DQN, env reward"
    env_id: intersection-v0
    reward: {name: env}
    llm: {backend: none}
  - name: intersection-llm-default
    reference: intersection-env
    label: "intersection: DQN, combined, mix adapter, default style"
    env_id: intersection-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-default, student: fresh, cache: false,
          options: {adapter: highway-135m-mix.gguf}}
tables:
  - title: "Scenario screens: trained and evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, success_rate, lane_changes_per_episode,
              mean_speed, train_wall_s]
figures: [eval_reward, behaviour, intervals]
