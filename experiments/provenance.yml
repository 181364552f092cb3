# Who pays the reward, and does the model add anything over its teacher? 10 seeds, 20k steps,
# trained on EnvPool, evaluated on highway-env (50 held-out episodes a run):
#   dqn-llm         the defaults: the bundled model with its shipped adapter and prompt
#                   (student-lookahead-conservative), its shipped reward student (shown faithful
#                   by its held-out agreement), no stand-in, the faithful pace
#   dqn-lookahead   the model's teacher, no model: the look-ahead backend in the same style,
#                   the same combined reward, answering every step itself
#   dqn-llm-former  the former default as a named variant: an untrained student, the prompt's
#                   look-ahead twin paying until it had labels, the model asked within the
#                   budget only (the defaults grid's dqn-llm runs, read as they were made)
#   dqn-env         the env reward (the defaults grid's runs)
# Seeds 0-9 are the screens' seeds; the pre-registered headline grid (headline.yml) has its own.
#   offline-llmrl experiment provenance --jobs 2 --no-video
name: provenance
title: "Who pays the reward: the faithful default, its teacher and the former default (10 seeds)"
description: >
  DQN on the combined reward from the bundled model with its shipped defaults (shipped reward
  student, no stand-in, faithful pace), from the look-ahead driver it was taught by (no model),
  and from the former default (untrained student, look-ahead twin as stand-in, budget pace),
  against DQN on the env reward. Trained on EnvPool, evaluated on highway-env's highway-fast-v0
  with fixed held-out seeds; each run's summary says which source paid each step.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
episodes: 50
eval_seed: 10000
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
  - name: dqn-llm
    label: "DQN, combined reward, bundled model (the defaults: shipped student, faithful pace)"
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, cache: false}
  - name: dqn-lookahead
    label: "DQN, combined reward, the look-ahead teacher (no model)"
    reward: {name: combined}
    llm: {backend: lookahead, prompt: student-lookahead-conservative}
  - name: dqn-llm-former
    label: "DQN, combined reward, bundled model (former default: fresh student, look-ahead stand-in, budget pace)"
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh,
          stand_in: twin, pace: budget, warmup_labels: 0, cache: false}
tables:
  - title: "Who pays the reward: trained on EnvPool, evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              mean_time_headway, rules_agreement, train_wall_s]
figures: [eval_reward, behaviour, intervals]
