# The scenarios grid's LLM cells where they missed the return target (two-way-v0 0.77x and
# intersection-v0 0.15x the env DQN's), read with another look-ahead style than the conservative
# one. two-way: the default style, whose teacher returns most there (30 seeded episodes,
# scripts/teacher_drive.py: default 8.73, conservative 7.47, aggressive 8.55). intersection: the
# aggressive style, the one teacher near the env DQN's return with no crash (30 seeded episodes,
# the look-ahead with the junction fixes of docs/safety.md: aggressive 4.31, 0 crashes, crosses
# 13; default 3.45, 0, 5; conservative 2.41, 0, 1; env DQN 4.96 with 0.42 crashes;
# results/reported/scenarios/teacher_drive_styles.json). The env cells are the scenarios grid's,
# setting for setting: copy its runs in (results/reported/scenarios/cells/<cell>__seed<n>, or a
# local results/scenarios/cells) and the runner skips them as this grid's.
name: scenario-screens
title: "Scenario screens: another look-ahead style where the conservative one lost return"
description: >
  DQN on the combined reward from the bundled model with the mix adapter, prompted with the
  default look-ahead style on two-way-v0 and the aggressive one on intersection-v0, against the
  env DQN; trained and evaluated on highway-env with fixed held-out seeds, as the scenarios grid.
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
    llm: {backend: llama, prompt: student-lookahead-default, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: intersection-env
    reference: intersection-env
    label: "intersection: DQN, env reward"
    env_id: intersection-v0
    reward: {name: env}
    llm: {backend: none}
  - name: intersection-llm-aggressive
    reference: intersection-env
    label: "intersection: DQN, combined, mix adapter, aggressive style"
    env_id: intersection-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-aggressive, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
tables:
  - title: "Scenario screens: trained and evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, success_rate, lane_changes_per_episode,
              mean_speed, train_wall_s]
figures: [eval_reward, behaviour, intervals]
