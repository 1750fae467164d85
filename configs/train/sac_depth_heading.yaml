# SAC on depth and heading hold; keys other than the runner keys go to stable_baselines3.SAC.
Kambara-DepthHeading-v0:
  algo: sac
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
  eval_freq: 20000
  n_eval_episodes: 3
  checkpoint_freq: 20000
