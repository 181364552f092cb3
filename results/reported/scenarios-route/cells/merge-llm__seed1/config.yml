env_id: merge-v0
algo: dqn
timesteps: 20000
seed: 1
n_envs: 1
env_config: {}
sim: highway-env
eval_sim: highway-env
hyperparams: {}
reward:
  name: combined
  weights: {}
  objective: conservative
  proxy_weights: {}
  credit: last
llm:
  backend: llama
  prompt: adapter-lookahead-conservative
  scene: null
  options:
    adapter: highway-135m-mix.gguf
  cache: false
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
      - 256
      - 256
    learning_rate: 0.0005
    buffer_size: 15000
    learning_starts: 200
    batch_size: 32
    gamma: 0.8
    train_freq: 1
    gradient_steps: 1
    target_update_interval: 50
    exploration_fraction: 0.7
    exploration_final_eps: 0.05
  model_id: SmolLM2-135M-Instruct.Q4_1.gguf:b179c9523d0e+highway-135m-mix.gguf:57e83978f132
  model_file: /work/main/models/SmolLM2-135M-Instruct.Q4_1.gguf
  budget: 0.05
  student_start: shipped 6bbfd9adb699df56.pt
  stand_in: none
  pace: faithful
  parallel: 1
  warmup_labels: 0
  faithful_at_start: false
