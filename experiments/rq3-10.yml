# RQ3 at 10 seeds: does the prompt change behaviour on the bundled model? The three look-ahead prompts the default adapter was taught (one style sentence
# each), DQN on the combined reward with the default weights; 20k steps trained on EnvPool,
# each run evaluated on 50 held-out highway-env episodes.
#   offline-llmrl experiment rq3-10 --jobs 2 --no-video
# About 10 minutes a run, two at a time on 2 cores: 30 runs, about 2.5 hours (it resumes).
# The default style's runs are the ones the defaults grid's dqn-llm had while that prompt was
# the default (the same settings). When this grid ran, only the default style had a pre-fit
# reward student: the other two started cold, paid by the look-ahead driver of their style
# until theirs had labels, and their cells say so (llm.student: fresh), so a rerun starts them
# the same way though the conservative style has a pre-fit student now.
name: rq3-10
title: "RQ3: does the prompt change behaviour? (bundled model, 10 seeds, trained on EnvPool)"
description: >
  DQN on the combined reward from the bundled model with each of the look-ahead prompts its
  default adapter learned (default, conservative, aggressive). Compared on lane changes per
  episode, time headway (mean, and share of time under 1 s), speed, collisions, agreement with
  the rules ranking and the env reward. Trained on EnvPool, evaluated on highway-env.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
episodes: 50         # evaluation episodes per run
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: student-lookahead-default
defaults:
  env_id: highway-fast-v0
  timesteps: 20000
  algo: dqn
  sim: envpool
  eval_sim: highway-env
  llm: {backend: llama}
  reward: {name: combined}
  checkpoint_every: 0
  save_replay_buffer: false
hyperparams: {}
cells:
  - name: student-lookahead-default
    label: "prompt student-lookahead-default"
    llm: {prompt: student-lookahead-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
  # these two ran before their prompts had a pre-fit student: they started fresh (cold)
  - name: student-lookahead-conservative
    label: "prompt student-lookahead-conservative"
    llm: {prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0}
  - name: student-lookahead-aggressive
    label: "prompt student-lookahead-aggressive"
    llm: {prompt: student-lookahead-aggressive, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0}
tables:
  - title: "RQ3 on the bundled model: does the prompt change behaviour?"
    metrics: [lane_changes_per_episode, mean_time_headway, share_headway_under_1s, mean_speed,
              collision_rate, rules_agreement, mean_env_reward]
figures: [eval_reward, behaviour, intervals]
