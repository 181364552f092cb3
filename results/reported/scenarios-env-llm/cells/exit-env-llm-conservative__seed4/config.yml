env_id: exit-v0
algo: dqn
timesteps: 20000
seed: 4
n_envs: 1
env_config: {}
sim: highway-env
eval_sim: highway-env
hyperparams: {}
reward:
  name: env-llm
  weights: {}
  objective: conservative
  proxy_weights: {}
  credit: last
llm:
  backend: llama
  prompt: student-lookahead-conservative
  scene: null
  options:
    adapter: highway-135m-mix-r1.gguf
  cache: false
  overlap: true
  budget: null
  audit: 0.01
  warmup_labels: 0
  student: fresh
  cold: rules
checkpoint_every: 0
save_replay_buffer: false
torch_threads: 1
progress_bar: false
