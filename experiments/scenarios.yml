# Beyond the straight highway: per scenario, DQN on the env reward against DQN on the combined
# reward from the bundled model with the settled defaults (the defaults grid's llm cells: the
# look-ahead prompt, a fresh reward student, no decision cache) and the adapter taught on the
# scenario mix in its first round (highway-135m-mix-r1.gguf, which these runs trained with:
# 0.90-1.00 agreement with the look-ahead on each of these envs, where the highway-taught
# default reads the intersection at 0.57-0.67; highway-135m-mix.gguf is its later round), trained
# and evaluated on highway-env's own env (the scene reads junctions from its road; EnvPool's
# observation does not), 20k steps (HighwayEnv's own DQN example length), 50 held-out
# episodes a run, with the scenario's success (offline_llmrl.junction.success) beside
# collision and return.
#   offline-llmrl experiment scenarios --jobs 2 --no-video
name: scenarios
title: "Scenarios: merge, roundabout, exit, two-way and intersection"
description: >
  DQN on each scenario's env reward against DQN on the combined reward from the bundled model,
  trained and evaluated on highway-env with fixed held-out seeds; the scenario's own success
  measure (merge passed, roundabout left by an exit, exit taken, intersection crossed) beside
  the collision rate and the return.
seeds: [0, 1, 2, 3, 4]
episodes: 50
eval_seed: 10000
# each cell is compared with its own scenario's env cell (its reference:)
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
  - name: merge-llm
    reference: merge-env
    label: "merge: DQN, combined, bundled model (mix adapter)"
    env_id: merge-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: roundabout-env
    reference: roundabout-env
    label: "roundabout: DQN, env reward"
    env_id: roundabout-v0
    reward: {name: env}
    llm: {backend: none}
  - name: roundabout-llm
    reference: roundabout-env
    label: "roundabout: DQN, combined, bundled model (mix adapter)"
    env_id: roundabout-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: exit-env
    reference: exit-env
    label: "exit: DQN, env reward"
    env_id: exit-v0
    reward: {name: env}
    llm: {backend: none}
  - name: exit-llm
    reference: exit-env
    label: "exit: DQN, combined, bundled model (mix adapter)"
    env_id: exit-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: two-way-env
    reference: two-way-env
    label: "two-way: DQN, env reward"
    env_id: two-way-v0
    reward: {name: env}
    llm: {backend: none}
  - name: two-way-llm
    reference: two-way-env
    label: "two-way: DQN, combined, bundled model (mix adapter)"
    env_id: two-way-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
  - name: intersection-env
    reference: intersection-env
    label: "intersection: DQN, env reward"
    env_id: intersection-v0
    reward: {name: env}
    llm: {backend: none}
  - name: intersection-llm
    reference: intersection-env
    label: "intersection: DQN, combined, bundled model (mix adapter)"
    env_id: intersection-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false,
          options: {adapter: highway-135m-mix-r1.gguf}}
tables:
  - title: "Scenarios: trained and evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, success_rate, lane_changes_per_episode,
              mean_speed, train_wall_s]
figures: [eval_reward, behaviour, intervals]
