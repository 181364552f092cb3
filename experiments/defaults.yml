# The defaults of `train --backend llama --reward combined` against the env reward, 10 seeds:
# the look-ahead-taught adapter of the bundled model, its conservative look-ahead prompt (the
# default since RQ3 at 10 seeds and the conservative-heldout grid), and the combined reward's
# weights from configs/rewards.yml (c = 3); each LLM cell's reward student starts untrained
# (llm.student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, not the pre-fit student) and it asks the model with no decision cache
# (llm.cache: false). Every cell trains 20k steps on EnvPool's port of highway-fast-v0 and is
# evaluated on highway-env's own env, 50 held-out episodes a run.
#   offline-llmrl experiment defaults --jobs 2 --no-video
# The cells name their backends: do not pass --backend to this grid.
name: defaults
title: "The default LLM-shaped agent against the env reward (10 seeds, trained on EnvPool)"
description: >
  DQN and PPO on the env reward against DQN and PPO on the combined reward from the bundled
  model with its shipped defaults: the look-ahead-taught adapter and its conservative prompt
  (student-lookahead-conservative) and the weights of configs/rewards.yml, with an untrained
  reward student and no decision cache. Trained on EnvPool, evaluated on highway-env's highway-fast-v0 with
  fixed held-out seeds.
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
  - name: ppo-env
    label: "PPO, env reward"
    algo: ppo
    reward: {name: env}
    llm: {backend: none}
  - name: dqn-llm
    label: "DQN, combined reward, bundled model (the defaults)"
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false}
  - name: ppo-llm
    label: "PPO, combined reward, bundled model (the defaults)"
    algo: ppo
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-conservative, student: fresh, stand_in: twin, pace: budget, warmup_labels: 0, cache: false}
tables:
  - title: "The default LLM-shaped agent: trained on EnvPool, evaluated on highway-env"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              mean_time_headway, rules_agreement, train_wall_s]
figures: [eval_reward, behaviour, intervals]
