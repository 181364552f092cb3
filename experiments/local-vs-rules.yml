# Does the bundled model's reward train as well as its teacher's? DQN on the combined reward
# with the llama backend (bundled SmolLM2-135M + the shipped adapter) against the same run with
# the rules backend it was taught by, same prompt and seeds. Run it without --backend (the two
# cells name theirs); the llama cells take about 12 minutes each on 2 cores.
name: local-vs-rules
title: "The bundled model's reward against its rules teacher's"
description: >
  DQN, combined reward, prompt adapter-default, 1500 steps: the llama backend (bundled base +
  shipped adapter) against the rules backend. Every agent is evaluated on the unshaped env with
  fixed seeds.
seeds: [0, 1, 2]
episodes: 50         # evaluation episodes per run (the paper's 5: --episodes 5)
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: dqn-rules
defaults:
  env_id: highway-fast-v0
  sim: highway-env  # its released runs trained there; --sim envpool trains it in minutes
  timesteps: 1500
  algo: dqn
  reward: {name: combined, weights: {c: 1.0}}  # the paper's weights, as released
  llm: {prompt: adapter-default}
  checkpoint_every: 0
hyperparams: {}
cells:
  - name: dqn-llama
    label: DQN, combined, llama (bundled + adapter)
    llm: {backend: llama}
  - name: dqn-rules
    label: DQN, combined, rules
    llm: {backend: rules}
tables:
  - title: "The bundled model's reward against its rules teacher's"
    metrics: [mean_env_reward, collision_rate, mean_speed, lane_changes_per_episode,
              mean_time_headway, share_headway_under_1s, rules_agreement]
figures: [learning_curves, eval_reward, behaviour, intervals]
