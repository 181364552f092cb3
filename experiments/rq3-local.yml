# RQ3 on the bundled model: does the prompt change behaviour when the LLM is local? The three
# adapter prompts (compact scene, one style sentence) that the shipped adapter was tuned on,
# under the llama backend (bundled base + adapter). About 1 step/s on 2 cores: the defaults take
# most of an hour; --backend rules runs the same grid in minutes, as its reference.
name: rq3-local
title: "RQ3 on the bundled model: does the prompt change behaviour?"
description: >
  DQN on the combined reward with the llama backend (bundled SmolLM2-135M + the shipped
  adapter) and each adapter prompt variant. Compared on lane changes per episode, time
  headway (mean, and share of time under 1 s), speed, collisions, agreement with the rules
  ranking, and the env reward on the unshaped env.
seeds: [0]
episodes: 50         # evaluation episodes per run (the paper's 5: --episodes 5)
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: adapter-default
defaults:
  env_id: highway-fast-v0
  sim: highway-env  # its released runs trained there; --sim envpool trains it in minutes
  timesteps: 1500
  llm: {backend: llama}
  algo: dqn
  reward: {name: combined}
  checkpoint_every: 0
hyperparams: {}
cells:
  - name: "{prompt}"
    label: "prompt {prompt}"
    sweep:
      llm.prompt: [adapter-default, adapter-conservative, adapter-aggressive]
tables:
  - title: "RQ3 on the bundled model: does the prompt change behaviour?"
    metrics: [lane_changes_per_episode, mean_time_headway, share_headway_under_1s, mean_speed,
              collision_rate, rules_agreement, mean_env_reward]
figures: [learning_curves, eval_reward, behaviour, intervals]
