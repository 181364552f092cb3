env_id: highway-fast-v0
algo: dqn
timesteps: 20000
seed: 1
n_envs: 1
env_config: {}
sim: envpool
eval_sim: highway-env
hyperparams: {}
reward:
  name: combined
  weights:
    a: 1.0
    b: 1.0
    c: 1.0
  objective: conservative
  proxy_weights: {}
  credit: last
llm:
  backend: llama
  prompt: student-lookahead-default
  scene: null
  options: {}
  cache: true
  overlap: true
  budget: null
  audit: 0.01
  warmup_labels: 0
  student: shipped
  cold: rules
checkpoint_every: 0
save_replay_buffer: false
torch_threads: 1
progress_bar: false
