# Pre-registered before any of its runs: the scenarios with a route. Per scenario, the env DQN
# against DQN on the settled defaults' reward (the combined reward, c = 3, of the bundled model
# under the default prompt adapter-lookahead-conservative, no decision cache, the faithful pace,
# no stand-in) with the shipped mix adapter of the route-aware round (highway-135m-mix.gguf once
# a round taught on the look-ahead that knows the scenario's goal reaches 0.95 held out on every
# scenario and is shipped under that name: models/adapters/README.md; not before; its text is
# the look-ahead text with the route rule's last line, prompts.ROUTE_RULE, and a lane change
# away from the goal's side marked so) and the reward student
# fitted for it (models/students, `scripts/fit_student.py --adapter highway-135m-mix.gguf
# --envs ...`), trained and evaluated on highway-env, 20k steps, 50 held-out episodes a run.
# Nothing in a cell is chosen per scenario: every LLM cell is the same settings on another
# env. The targets are configs/targets-scenarios.yml's (success at least the env DQN's, no more
# crashes, 0.9x the return; two-way: configs/targets.yml's return and collisions), judged by
# the interval of the difference over the 5 seeds:
#   offline-llmrl compare targets X=scenarios-route:<s>-llm --env E=scenarios-route:<s>-env \
#       --targets configs/targets-scenarios.yml
# The env cells are the scenarios grid's, setting for setting: copy its released runs in
# (results/reported/scenarios/cells/<s>-env__seed<n>) and the runner skips them.
#   offline-llmrl experiment scenarios-route --jobs 2 --no-video
name: scenarios-route
title: "Scenarios with a route: the shipped mix adapter's reward against the env reward"
description: >
  DQN on each scenario's env reward against DQN on the combined reward from the bundled model
  with the settled defaults, the route-aware mix adapter and its reward student, on merge-v0,
  roundabout-v0, exit-v0, intersection-v0 and two-way-v0; trained and evaluated on highway-env
  with fixed held-out seeds, the scenario's success beside collisions and return.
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
  - name: roundabout-env
    reference: roundabout-env
    label: "roundabout: DQN, env reward"
    env_id: roundabout-v0
    reward: {name: env}
    llm: {backend: none}
  - name: roundabout-llm
    reference: roundabout-env
    label: "roundabout: DQN, combined, bundled model (route-aware mix adapter, its reward student)"
    env_id: roundabout-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: adapter-lookahead-conservative, cache: false,
          options: {adapter: highway-135m-mix.gguf}}
  - name: exit-env
    reference: exit-env
    label: "exit: DQN, env reward"
    env_id: exit-v0
    reward: {name: env}
    llm: {backend: none}
  - name: exit-llm
    reference: exit-env
    label: "exit: DQN, combined, bundled model (route-aware mix adapter, its reward student)"
    env_id: exit-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: adapter-lookahead-conservative, cache: false,
          options: {adapter: highway-135m-mix.gguf}}
  - name: intersection-env
    reference: intersection-env
    label: "intersection: DQN, env reward"
    env_id: intersection-v0
    reward: {name: env}
    llm: {backend: none}
  - name: intersection-llm
    reference: intersection-env
    label: "intersection: DQN, combined, bundled model (route-aware mix adapter, its reward student)"
    env_id: intersection-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: adapter-lookahead-conservative, cache: false,
          options: {adapter: highway-135m-mix.gguf}}
  - name: merge-env
    reference: merge-env
    label: "merge: DQN, env reward"
    env_id: merge-v0
    reward: {name: env}
    llm: {backend: none}
  - name: merge-llm
    reference: merge-env
    label: "merge: DQN, combined, bundled model (route-aware mix adapter, its reward student)"
    env_id: merge-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: adapter-lookahead-conservative, cache: false,
          options: {adapter: highway-135m-mix.gguf}}
  - name: two-way-env
    reference: two-way-env
    label: "two-way: DQN, env reward"
    env_id: two-way-v0
    reward: {name: env}
    llm: {backend: none}
  - name: two-way-llm
    reference: two-way-env
    label: "two-way: DQN, combined, bundled model (route-aware mix adapter, its reward student)"
    env_id: two-way-v0
    reward: {name: combined}
    llm: {backend: llama, prompt: adapter-lookahead-conservative, cache: false,
          options: {adapter: highway-135m-mix.gguf}}
tables:
  - title: "Scenarios with a route: trained and evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, success_rate, lane_changes_per_episode,
              mean_speed, train_wall_s]
figures: [eval_reward, behaviour, intervals]
