# The combined reward's weights on the two-way road, where the shaped agent crashes in 1 of 25
# episodes against the env DQN's 2 in 5 but returns 0.77-0.78x (scenarios grid, conservative;
# scenario screens, default style): 2.53 of the 2.87 points it gives up are speed (26.7-26.9
# against 29.0 m/s; docs/results.md, "Scenarios"). At c = 3 an agreeing step pays
# sigmoid(a*v + 3) = 0.95-0.98 whatever the speed (v: 0 at 20 m/s, 1 from 30), so the speed
# term barely moves the reward; at the paper's c = 1 speed and agreement weigh alike
# (0.73-0.88 against 0.50-0.73), the lever intersection-weights tries at the intersection.
# The default style, the look-ahead that returns most there (8.73 on 30 episodes). The env
# cell is the scenarios grid's, setting for setting: copy its released runs in
# (results/reported/scenarios/cells/two-way-env__seed<n>) and the runner skips them.
name: two-way-weights
title: "Two-way road: the combined reward at the paper's weights"
description: >
  DQN on the combined reward from the bundled model with the mix adapter at c = 1 (the paper's
  equal weights), prompted with the default look-ahead style, against the env DQN, on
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
  - name: two-way-env
    reference: two-way-env
    label: "two-way: DQN, env reward"
    env_id: two-way-v0
    reward: {name: env}
    llm: {backend: none}
  - name: two-way-llm-default-c1
    reference: two-way-env
    label: "two-way: DQN, combined at c = 1, mix adapter, default style"
    env_id: two-way-v0
    reward: {name: combined, weights: {c: 1.0}}
    llm: {backend: llama, prompt: student-lookahead-default, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
tables:
  - title: "Two-way road at the paper's weights: trained and evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, mean_speed, lane_changes_per_episode, train_wall_s]
figures: [eval_reward, behaviour, intervals]
