# Safety screens: which lever makes the default LLM-shaped DQN safer? Every cell trains 20k
# steps on EnvPool's C++ port of highway-fast-v0 (minutes a run) and is evaluated on
# highway-env's own env, 50 held-out episodes a run.
#   offline-llmrl experiment safety-screens --jobs 2 --no-video
# The cells name their backends: do not pass --backend to this grid.
name: safety-screens
title: "Safety screens: the levers of the LLM-shaped DQN, trained on EnvPool"
description: >
  DQN and PPO on the env reward against DQN (and PPO) on the combined reward from the bundled
  model (amortized by its reward student): the default rules-taught adapter, the look-ahead-
  taught adapter with its look-ahead prompt, and the combined reward's collision weight b and
  LLM weight c moved one at a time; the look-ahead backend itself (no model) as the teacher's
  ceiling. Trained on EnvPool, evaluated on highway-env's highway-fast-v0 with fixed held-out
  seeds.
seeds: [0, 1, 2, 3, 4]
episodes: 50         # evaluation episodes per run
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: dqn-env
defaults:
  env_id: highway-fast-v0
  timesteps: 20000
  algo: dqn
  sim: envpool
  eval_sim: highway-env
  checkpoint_every: 0
  save_replay_buffer: false
hyperparams: {}
# The weights a cell leaves out come from configs/rewards.yml (c = 3 since these screens); the
# cells pin c = 1, the weights they were run with.
cells:
  - name: dqn-env
    label: "DQN, env reward"
    reward: {name: env}
    llm: {backend: none}
  - name: ppo-env
    label: "PPO, env reward"
    algo: ppo
    reward: {name: env}
    llm: {backend: none}
  - name: dqn-llm
    label: "DQN, combined, bundled model (the default before these screens: the rules-taught adapter, c=1)"
    reward: {name: combined, weights: {c: 1.0}}
    llm: {backend: llama, prompt: student-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
  - name: dqn-llm-lookahead
    label: "DQN, combined, bundled model with the look-ahead-taught adapter and prompt"
    reward: {name: combined, weights: {c: 1.0}}
    llm:
      backend: llama
      prompt: student-lookahead-default
      student: fresh
      stand_in: twin
      pace: budget
      warmup_labels: 0
      options: {adapter: models/adapters/highway-135m-lookahead.gguf}
  - name: dqn-lookahead
    label: "DQN, combined, the look-ahead backend itself (no model: the teacher's ceiling)"
    reward: {name: combined, weights: {c: 1.0}}
    llm: {backend: lookahead}
  - name: ppo-llm
    label: "PPO, combined, bundled model (default adapter)"
    algo: ppo
    reward: {name: combined, weights: {c: 1.0}}
    llm: {backend: llama, prompt: student-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
  - name: dqn-llm-b4
    label: "DQN, combined, bundled model, collision weight b=4"
    reward: {name: combined, weights: {b: 4.0, c: 1.0}}
    llm: {backend: llama, prompt: student-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
  - name: dqn-llm-c3
    label: "DQN, combined, bundled model, LLM weight c=3"
    reward: {name: combined, weights: {c: 3.0}}
    llm: {backend: llama, prompt: student-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
  - name: dqn-llm-lookahead-c3
    label: "DQN, combined, bundled model with the look-ahead-taught adapter and prompt, LLM weight c=3"
    reward: {name: combined, weights: {c: 3.0}}
    llm:
      backend: llama
      prompt: student-lookahead-default
      student: fresh
      stand_in: twin
      pace: budget
      warmup_labels: 0
      options: {adapter: models/adapters/highway-135m-lookahead.gguf}
  - name: dqn-llm-c5
    label: "DQN, combined, bundled model, LLM weight c=5"
    reward: {name: combined, weights: {c: 5.0}}
    llm: {backend: llama, prompt: student-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
tables:
  - title: "Safety screens: trained on EnvPool, evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              mean_time_headway, rules_agreement, train_wall_s]
figures: [eval_reward, behaviour, intervals]
