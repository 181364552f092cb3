# What an amortized step is paid while the reward student is untrained: the prompt's rules twin,
# or no LLM term (the env reward). Both start from an untrained student (llm.student: fresh),
# so the first steps are cold; with the shipped pre-fit student an amortized run on the bundled
# model is never cold. Short: the cold phase is the first few hundred steps.
name: cold-start
title: "Cold start: what an untrained reward student's steps are paid"
description: >
  DQN on the combined reward from the bundled model (amortized, budget 0.05), starting from an
  untrained reward student: while it has fewer than 32 labels a step is paid the rules driver's
  answer for the prompt (cold rules) or the env reward alone (cold none).
seeds: [0, 1, 2]
episodes: 50
eval_seed: 10000
reference: cold-rules
defaults:
  env_id: highway-fast-v0
  sim: highway-env  # its released runs trained there; --sim envpool trains it in minutes
  timesteps: 2000
  algo: dqn
  checkpoint_every: 0
  reward: {name: combined, weights: {c: 1.0}}  # the paper's weights, as released
  llm: {backend: llama, prompt: student-default, student: fresh, pace: budget, warmup_labels: 0}
hyperparams: {}
cells:
  - name: cold-rules
    label: "cold start paid the rules twin"
    llm: {stand_in: twin}
  - name: cold-none
    label: "cold start paid no LLM term"
    llm: {stand_in: none}
tables:
  - title: "Cold start: rules twin against no LLM term (2k steps)"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              rules_agreement, last20_shaped_return]
figures: [eval_reward, intervals]
video: false
