# RQ2 at 10 seeds: which shaping wins on the bundled model? Every cell is the LLM-shaped agent
# that was the default of `train --backend llama` when it ran (the look-ahead-taught adapter,
# the prompt student-lookahead-default and its pre-fit reward student; the default prompt is now
# the conservative one, see defaults.yml) with one reward changed;
# 20k steps trained on EnvPool, each run evaluated on 50 held-out highway-env episodes.
#   offline-llmrl experiment rq2-10 --jobs 2 --no-video
# About 10 minutes a run, two at a time on 2 cores: 50 runs, about 4 hours (it resumes).
# combined-c3 is rq3-10's student-lookahead-default cell, setting for setting: copy its runs
# into cells/ (results/reported/rq3-10/cells/student-lookahead-default__seed<k> to
# cells/combined-c3__seed<k>) and the grid skips them.
name: rq2-10
title: "RQ2: which shaping wins? (bundled model, 10 seeds, trained on EnvPool)"
description: >
  DQN on the absolute LLM reward (1 for the model's answer), on the next-best reward (0.5 for
  its second answer) and on the combined sigmoid reward with the LLM weight c swept against the
  env weights a (speed) and b (collision), both 1. The model, prompt and reward student are the
  defaults. Trained on EnvPool, evaluated on highway-env's highway-fast-v0.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
episodes: 50         # evaluation episodes per run
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: combined-c3
defaults:
  env_id: highway-fast-v0
  timesteps: 20000
  algo: dqn
  sim: envpool
  eval_sim: highway-env
  llm: {backend: llama, prompt: student-lookahead-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
  checkpoint_every: 0
  save_replay_buffer: false
hyperparams: {}
cells:
  - name: absolute
    label: absolute
    reward: {name: absolute}
  - name: next-best
    label: next-best
    reward: {name: next-best}
    llm: {student: fresh, stand_in: twin, pace: budget, warmup_labels: 0}  # no student is shipped for its two answers: it started cold
  - name: combined-c3
    label: "combined, c=3 (the default: configs/rewards.yml)"
    reward: {name: combined}  # no weights given, as the defaults grid's dqn-llm
  - name: combined-c{c}
    label: combined, c={c}
    reward: {name: combined, weights: {a: 1.0, b: 1.0, c: 1.0}}
    sweep:
      reward.weights.c: [0.5, 1.0]
tables:
  - title: "RQ2a: absolute vs next-best vs combined (c = 1, the paper's; c = 3, the default)"
    cells: [absolute, next-best, combined-c1, combined-c3]
    metrics: [mean_env_reward, collision_rate, mean_speed, lane_changes_per_episode,
              rules_agreement]
  - title: "RQ2b: combined reward, LLM weight c against env weights a = b = 1"
    cells: ["combined-c*"]
    metrics: [mean_env_reward, collision_rate, mean_speed, lane_changes_per_episode,
              rules_agreement]
figures: [eval_reward, behaviour, intervals]
