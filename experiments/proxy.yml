# The episode-level proxy reward (Kwon et al.): is an agent trained on a judge's Yes/No judged
# Yes more often than one trained on the env reward? 5k steps x 3 seeds; about 2-4 minutes a
# run on 2 cores. The cells name their judges: do not pass --backend to this grid.
name: proxy
title: "Proxy reward: DQN on the env reward against DQN on a judge's episode verdict"
description: >
  DQN on the env reward against DQN paid the conservative objective's episode verdict, by the
  rules judge (prompts/proxy/conservative/rule.yml) and by the bundled model taught to judge
  (its judge adapter, on the marked student-conservative prompt). The verdict is paid on the
  episode's last step with gamma 0.97 and 10-step returns (the defaults for a proxy DQN run).
  Every agent is evaluated on the unshaped env with fixed seeds, and the same evaluation
  episodes are judged by both judges.
seeds: [0, 1, 2]
episodes: 50         # evaluation episodes per run (the paper's 5: --episodes 5)
eval_seed: 10000     # episode i from seed 10000 + i, held out from training (evaluate.EVAL_SEED)
reference: dqn-env
video: false
judges:
  objective: conservative
  by: [rules, llama]
defaults:
  env_id: highway-fast-v0
  sim: highway-env  # its released runs trained there; --sim envpool trains it in minutes
  timesteps: 5000
  algo: dqn
  checkpoint_every: 0
hyperparams: {}
cells:
  - name: dqn-env
    label: DQN, env reward
    reward: {name: env}
    llm: {backend: none}
  - name: proxy-rules
    label: DQN, proxy reward (rules judge)
    reward: {name: proxy, objective: conservative}
    llm: {backend: rules}
  - name: proxy-llama
    label: DQN, proxy reward (bundled judge)
    reward: {name: proxy, objective: conservative}
    llm: {backend: llama}
tables:
  - title: "Judged on the same evaluation episodes (conservative objective)"
    metrics: [yes_rate_rules, yes_rate_llama, collision_rate, lane_changes_per_min,
              mean_time_headway, mean_speed, mean_env_reward]
figures: [learning_curves, eval_reward, intervals]
