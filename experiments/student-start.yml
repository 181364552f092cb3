# Where the reward student starts: the shipped pre-fit student against a fresh one, on the
# defaults of `train --backend llama --reward combined` (the look-ahead-taught adapter, its
# conservative prompt, c = 3), DQN, 20k steps trained on EnvPool, each run evaluated on 50
# held-out highway-env episodes. A fresh student is untrained: until it has labels the run pays
# the prompt's deterministic twin, the conservative look-ahead driver (llm.cold: rules), so the
# teacher itself shapes the first steps. rq3-10's conservative cell ran this way, before that
# prompt had a pre-fit student (collision 0.072 [0.040, 0.106] against the defaults' 0.118).
#   offline-llmrl experiment student-start --jobs 2 --no-video
# The decision cache matters here: a cached answer is the model's own, paid at no cost, so on a
# machine that has run this prompt before most steps are paid by the model's exact answers (the
# defaults grid's runs: 61-70 % from the cache), and on a new machine most are paid by the
# student. shipped-cold-cache runs without the cache (llm.cache: false): what `train` gives on
# a fresh set-up.
# shipped and ppo-shipped are the defaults grid's dqn-llm and ppo-llm from before a fresh
# student was the default (the defaults grid's git history, setting for setting). Its
# fresh-cold-cache is the defaults grid's dqn-llm now: the same runs.
name: student-start
title: "Where the reward student starts: shipped pre-fit or fresh (bundled model, 10 seeds)"
description: >
  DQN on the combined reward from the bundled model with its defaults (the look-ahead-taught
  adapter, the conservative look-ahead prompt, the weights of configs/rewards.yml), its reward
  student started from the one shipped for that prompt or from scratch (the look-ahead driver
  pays until it has labels). Trained on EnvPool, evaluated on highway-env's highway-fast-v0.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
episodes: 50         # evaluation episodes per run
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: shipped
defaults:
  env_id: highway-fast-v0
  timesteps: 20000
  algo: dqn
  sim: envpool
  eval_sim: highway-env
  reward: {name: combined}
  checkpoint_every: 0
  save_replay_buffer: false
hyperparams: {}
cells:
  - name: shipped
    label: "the shipped pre-fit student, warm cache (the defaults grid's dqn-llm before the fresh default)"
    llm: {backend: llama, prompt: student-lookahead-conservative, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
  - name: shipped-cold-cache
    label: "the shipped student, no decision cache (a new user's first run)"
    llm: {backend: llama, prompt: student-lookahead-conservative, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0, cache: false}
  - name: fresh-cold-cache
    label: "a fresh student, no decision cache: the look-ahead driver pays until it has labels"
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false}
  - name: ppo-shipped
    label: "PPO, the shipped student (the defaults grid's ppo-llm before the fresh default)"
    algo: ppo
    llm: {backend: llama, prompt: student-lookahead-conservative, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
tables:
  - title: "Where the reward student starts"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              mean_time_headway, rules_agreement, train_wall_s]
figures: [eval_reward, behaviour, intervals]
