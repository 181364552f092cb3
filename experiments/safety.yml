# Safety: can a shaped reward make DQN safer than the env reward at HighwayEnv's own length?
# Full length by default (20k steps, about 8-10 minutes a run on 2 cores); --timesteps 2000
# for a quick look. The cells name their backends: do not pass --backend to this grid.
name: safety
title: "Safety: shaped rewards against the env reward at 20k steps"
description: >
  DQN on the env reward against DQN on shaped rewards from the rules backend (the current
  headway only) and the look-ahead backend (each action projected a few seconds ahead), with
  the bundled model re-taught by the look-ahead (student-lookahead prompt, its own adapter),
  and screening cells (first seed only) that move the combined reward's collision weight b and
  LLM weight c one at a time. Every agent is evaluated on the
  unshaped env with fixed seeds.
seeds: [0, 1, 2]
episodes: 50         # evaluation episodes per run (the paper's 5: --episodes 5)
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: dqn-env
defaults:
  env_id: highway-fast-v0
  sim: highway-env  # its released runs trained there; --sim envpool trains it in minutes
  timesteps: 20000
  algo: dqn
  checkpoint_every: 0
hyperparams: {}
cells:
  - name: dqn-env
    label: DQN, env reward
    reward: {name: env}
    llm: {backend: none}
  - name: combined-rules
    label: "combined, rules (a=b=c=1, the paper's weights)"
    reward: {name: combined, weights: {c: 1.0}}  # the paper's weights, as released
    llm: {backend: rules}
  - name: combined-lookahead
    label: "combined, look-ahead (a=b=c=1)"
    reward: {name: combined, weights: {c: 1.0}}  # the paper's weights, as released
    llm: {backend: lookahead}
  - name: llama-lookahead
    label: "combined, bundled model re-taught by the look-ahead (amortized, a=b=c=1)"
    reward: {name: combined, weights: {c: 1.0}}  # the paper's weights, as released
    llm:
      backend: llama
      prompt: student-lookahead-default
      options: {adapter: models/adapters/highway-135m-lookahead.gguf}
  # screening cells: the weights one at a time, on the first seed only
  - name: combined-lookahead-b4
    label: "combined, look-ahead, collision weight b=4 (screen, 1 seed)"
    reward: {name: combined, weights: {b: 4.0, c: 1.0}}
    llm: {backend: lookahead}
    max_seeds: 1
  - name: combined-lookahead-c3
    label: "combined, look-ahead, LLM weight c=3 (screen, 1 seed)"
    reward: {name: combined, weights: {c: 3.0}}
    llm: {backend: lookahead}
    max_seeds: 1
tables:
  - title: "Safety: shaped rewards against the env reward"
    metrics: [mean_env_reward, collision_rate, lane_changes_per_episode, mean_speed,
              mean_time_headway, share_headway_under_1s, rules_agreement, train_wall_s]
figures: [learning_curves, eval_reward, behaviour, intervals]
