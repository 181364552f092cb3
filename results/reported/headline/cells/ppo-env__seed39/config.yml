env_id: highway-fast-v0
algo: ppo
timesteps: 20000
seed: 39
n_envs: 1
env_config: {}
sim: envpool
eval_sim: highway-env
hyperparams: {}
reward:
  name: env
  weights: {}
  objective: conservative
  proxy_weights: {}
  credit: last
llm:
  backend: none
  prompt: paper
  scene: null
  options: {}
  cache: true
  overlap: true
  budget: null
  audit: 0.01
  warmup_labels: null
  student: shipped
  stand_in: none
  pace: faithful
  parallel: 1
checkpoint_every: 0
save_replay_buffer: false
torch_threads: 1
progress_bar: false
resolved:
  hyperparams:
    policy: MlpPolicy
    policy_kwargs:
      net_arch:
        pi:
        - 256
        - 256
        vf:
        - 256
        - 256
    learning_rate: 0.0005
    n_steps: 512
    batch_size: 64
    n_epochs: 10
    gamma: 0.8
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
