# SB3 DQN hyperparameters keyed by env id (rl-zoo style); `default` fills what an entry lacks.
default:
  policy: MlpPolicy
  policy_kwargs: {net_arch: [256, 256]}
  learning_rate: 5.0e-4
  buffer_size: 15000
  learning_starts: 200
  batch_size: 32
  gamma: 0.8
  train_freq: 1
  gradient_steps: 1
  target_update_interval: 50
  exploration_fraction: 0.7
  exploration_final_eps: 0.05
highway-fast-v0:
  learning_starts: 200
highway-v0:
  learning_starts: 200
# a per-episode reward (the proxy verdict on the last step): a discount fit for a 30-step
# episode, 0.97 ** 29 = 0.41 (gamma 0.8 gives 0.0015), and 10-step returns, so one update
# carries the verdict 10 steps back (SB3's NStepReplayBuffer sums the stored rewards when it
# samples, so a verdict written back late is in every return that spans it);
# scripts/proxy_credit.py measures both
proxy:
  gamma: 0.97
  n_steps: 10
