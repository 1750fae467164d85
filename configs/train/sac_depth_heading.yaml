# SAC on depth and heading hold. An rl-zoo3 hyperparameter file (python -m rl_zoo3.train
# --algo sac ...; see ppo_depth_heading.yaml): keys of the env-id block other than
# rl-zoo3's own go to stable_baselines3.SAC; the `kambara` block is for `kambara train`.
Kambara-DepthHeading-v0:
  n_timesteps: 100000
  policy: MlpPolicy
  n_envs: 1
  normalize: {norm_obs: true, norm_reward: false}
  learning_rate: 7.3e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.98
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: {net_arch: [128, 128]}
kambara:
  algo: sac
  eval_freq: 20000
  n_eval_episodes: 3
  checkpoint_freq: 20000
