# Parity of the simulators: does an agent trained on EnvPool's C++ port of highway-fast-v0 drive
# as well on highway-env's own env as one trained there? Every agent is evaluated on highway-env
# (the reference) under the 50-episode held-out protocol, whichever sim trained it.
#   offline-llmrl experiment sim --jobs 2
# The highway-env cells cost 17-32 minutes a run on 2 cores, the EnvPool cells 1-6.
# The combined-reward cells are the LLM-shaped agent that was the default when the grid ran (the
# bundled model with the prompt student-lookahead-default and its pre-fit student, the default
# weights; the default prompt is now the conservative one), the EnvPool one setting for
# setting: copy results/reported/rq3-10/cells/student-lookahead-default__seed<k> to
# cells/llm-envpool__seed<k> for k in 0-9 and the grid skips them (with their model.zip). The
# env-envpool cell is safety-10's dqn-env setting for setting (cells/dqn-env__seed<k>).
#
# Parity is judged as equivalence, by margins stated on 2026-12-24 before seeds 5-9 of the
# highway-env cells ran: EnvPool's training is equivalent where the 90 % interval of the
# difference EnvPool - highway-env (two one-sided tests at 0.05) lies inside -m..+m on the
# return IQM (m = 1.0) and on the collision rate (m = 0.10), at 10 runs a cell.
name: sim
title: "Simulators: training on EnvPool against highway-env, evaluated on highway-env"
description: >
  The env DQN and the combined-reward DQN on the bundled model with the look-ahead prompt
  student-lookahead-default (amortized by its pre-fit reward student), each trained 20k steps on highway-env's highway-fast-v0 and on
  EnvPool's C++ port of it, all evaluated on highway-env's highway-fast-v0 with fixed
  held-out seeds.
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
episodes: 50         # evaluation episodes per run
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: env-highway-env
equivalence:
  confidence: 0.90
  min_runs: 10
  margins: {return_iqm: 1.0, collision_rate: 0.10}
  pairs: [[env-envpool, env-highway-env], [llm-envpool, llm-highway-env]]
defaults:
  env_id: highway-fast-v0
  timesteps: 20000
  algo: dqn
  checkpoint_every: 0
  save_replay_buffer: false
  eval_sim: highway-env
hyperparams: {}
cells:
  - name: env-highway-env
    label: "DQN, env reward, trained on highway-env"
    sim: highway-env
    reward: {name: env}
    llm: {backend: none}
  - name: env-envpool
    label: "DQN, env reward, trained on EnvPool"
    sim: envpool
    reward: {name: env}
    llm: {backend: none}
  - name: llm-highway-env
    label: "DQN, combined reward (bundled model), trained on highway-env"
    sim: highway-env
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
  - name: llm-envpool
    label: "DQN, combined reward (bundled model), trained on EnvPool"
    sim: envpool
    reward: {name: combined}
    llm: {backend: llama, prompt: student-lookahead-default, student: shipped, stand_in: twin, pace: budget, warmup_labels: 0}
tables:
  - title: "Training sim against evaluation on highway-env"
    metrics: [mean_env_reward, collision_rate, mean_speed, lane_changes_per_episode,
              rules_agreement, train_wall_s]
figures: [eval_reward, intervals]
