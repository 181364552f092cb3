# Safety at 10 seeds under the settled defaults: does a shaped reward make DQN safer than the
# env reward? The combined reward with its default weights (configs/rewards.yml, c = 3) from
# the rules backend (the current headway only), the look-ahead backend (each action projected
# a few seconds ahead: the bundled model's teacher) and the bundled model itself (the default
# agent), against the env reward; 20k steps trained on EnvPool, each run evaluated on 50
# held-out highway-env episodes.
#   offline-llmrl experiment safety-10 --jobs 2 --no-video
# The rules and look-ahead cells need no model: about 3 minutes a run, two at a time on 2
# cores, 20 runs in about 35 minutes. dqn-env and dqn-llm are cells of other grids, setting
# for setting: copy their runs into cells/ (results/reported/defaults/cells/dqn-env__seed<k>,
# and rq3-10's student-lookahead-default__seed<k> as dqn-llm__seed<k>) and the grid skips them.
# The cells name their backends: do not pass --backend to this grid.
name: safety-10
title: "Safety: shaped rewards against the env reward (10 seeds, trained on EnvPool)"
description: >
  DQN on the env reward against DQN on the combined reward (the default weights) from the
  rules backend, the look-ahead backend and the bundled model (the look-ahead-taught adapter,
  the prompt student-lookahead-default, the default when the grid ran, and its pre-fit reward
  student). Trained on EnvPool,
  evaluated on highway-env's highway-fast-v0 with fixed held-out seeds.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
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
cells:
  - name: dqn-env
    label: "DQN, env reward"
    reward: {name: env}
    llm: {backend: none}
  - name: dqn-rules
    label: "DQN, combined reward, rules backend (current headway)"
    reward: {name: combined}
    llm: {backend: rules}
  - name: dqn-lookahead
    label: "DQN, combined reward, look-ahead backend (the model's teacher)"
    reward: {name: combined}
    llm: {backend: lookahead}
  - name: dqn-llm
    label: "DQN, combined reward, bundled model (the defaults)"
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
tables:
  - title: "Safety: shaped rewards against the env reward, trained on EnvPool"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              mean_time_headway, share_headway_under_1s, rules_agreement, train_wall_s]
figures: [eval_reward, behaviour, intervals]
