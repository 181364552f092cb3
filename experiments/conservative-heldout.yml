# Held-out training seeds for the conservative prompt: at 10 seeds of rq3-10 (seeds 0-9) the
# bundled model with the look-ahead conservative prompt gave the safest DQN of the 10-seed
# grids. A prompt picked from a grid's seeds is read on the seeds it was picked with; this grid
# trains new agents, on training seeds 10-19 that no grid had used when it first ran, against
# the env DQN on the same seeds (its later cells dqn-llm-shipped and dqn-llm-fresh were read to
# choose the fresh student, so these seeds are not held out from that choice; only the
# headline grid's seeds 30-39 are), under the same protocol (20k steps on EnvPool, 50 highway-env episodes from seed 10000).
#   offline-llmrl experiment conservative-heldout --jobs 2 --no-video
# 150-350 s a run two at a time: its 20 runs took 40 min on 2 cores (measured). They ran
# before the conservative prompt had a pre-fit reward student (cold start, as in rq3-10); a
# rerun now starts from the shipped one. dqn-llm-shipped is what `train --backend llama --reward
# combined` gives on a fresh set-up (the shipped student, no decision cache: llm.cache false;
# see student-start.yml), added after the defaults grid; dqn-llm-fresh the same with a fresh
# student (llm.student: fresh), so the two starts meet under one cache condition.
name: conservative-heldout
title: "The conservative prompt on training seeds 10-19 (trained on EnvPool)"
description: >
  DQN on the combined reward from the bundled model with the look-ahead conservative prompt
  (rq3-10's student-lookahead-conservative cell, setting for setting) against DQN on the env
  reward (the defaults grid's dqn-env), both on training seeds 10-19, which no other grid
  trained (they took part in choosing the fresh student: not held out from that choice). Trained on EnvPool, evaluated on highway-env's highway-fast-v0.
seeds: [10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
episodes: 50         # evaluation episodes per run
eval_seed: 10000     # episode i from seed 10000 + i (evaluate.EVAL_SEED): every grid's episodes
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
cells:
  - name: dqn-env
    label: "DQN, env reward"
    reward: {name: env}
    llm: {backend: none}
  - name: dqn-llm-conservative
    label: "DQN, combined reward, bundled model, look-ahead conservative prompt"
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0}
  - name: dqn-llm-shipped
    label: "DQN, the defaults on a fresh set-up: the shipped reward student, no decision cache"
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0, cache: false}
  - name: dqn-llm-fresh
    label: "DQN, the defaults with a fresh reward student, no decision cache"
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false}
tables:
  - title: "The conservative prompt on training seeds 10-19"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              mean_time_headway, rules_agreement]
figures: [eval_reward, behaviour, intervals]
