# The PPO of `kambara compare` (depth and heading hold, thesis sensors). Trained twice,
# on truth and on filtered observations; `kambara compare` sets n_timesteps
# (600000 by default, 120000 with --quick).
Kambara-DepthHeading-v0:
  algo: ppo
  n_timesteps: 600000
  policy: MlpPolicy
  n_envs: 4
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 512
  batch_size: 256
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 5.0e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -1.0}
  env_kwargs: {sensors: thesis}
  checkpoint_freq: 50000
