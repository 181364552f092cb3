# SB3 PPO hyperparameters keyed by env id (rl-zoo style); `default` fills what an entry lacks.
default:
  policy: MlpPolicy
  policy_kwargs: {net_arch: {pi: [256, 256], vf: [256, 256]}}
  learning_rate: 5.0e-4
  n_steps: 512
  batch_size: 64
  n_epochs: 10
  gamma: 0.8
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
highway-fast-v0: {}
highway-v0: {}
