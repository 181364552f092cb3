# The pre-registered headline grid: training seeds 30-39 are used by this grid alone (no screen,
# no choice of a default read them), with the settled defaults of `train --backend llama
# --reward combined`: the bundled model with its shipped adapter, prompt
# (student-lookahead-conservative) and reward student, no stand-in, the faithful pace, c = 3.
# Beside it the env DQN, the env PPO and the model's teacher (the look-ahead backend in the
# default's style, the same reward). 20k steps on EnvPool, 50 held-out highway-env episodes a run.
# The README's headline table and its targets are read here.
#   offline-llmrl experiment headline --jobs 2 --no-video
name: headline
title: "The headline: the defaults on seeds no choice touched (30-39)"
description: >
  DQN and PPO on the env reward, DQN on the combined reward from the bundled model with its
  settled defaults (shipped reward student, no stand-in, faithful pace), and DQN on the same
  reward from the look-ahead driver the model was taught by. Training seeds 30-39, used by no
  screen and no choice; trained on EnvPool, evaluated on highway-env's highway-fast-v0 with
  fixed held-out episode seeds.
seeds: [30, 31, 32, 33, 34, 35, 36, 37, 38, 39]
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
  - name: ppo-env
    label: "PPO, env reward"
    algo: ppo
    reward: {name: env}
    llm: {backend: none}
  - name: dqn-llm
    label: "DQN, combined reward, bundled model (the defaults)"
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, cache: false}
  - name: dqn-lookahead
    label: "DQN, combined reward, the look-ahead teacher (no model)"
    reward: {name: combined}
    llm: {backend: lookahead, prompt: student-lookahead-conservative}
tables:
  - title: "The headline: trained on EnvPool (seeds 30-39), evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              mean_time_headway, rules_agreement, train_wall_s]
figures: [eval_reward, behaviour, intervals]
