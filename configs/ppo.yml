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
# a per-episode reward (the proxy verdict on the last step): a discount fit for a 30-step
# episode, 0.97 ** 29 = 0.41 (gamma 0.8 gives 0.0015); scripts/proxy_credit.py measures it
proxy:
  gamma: 0.97
