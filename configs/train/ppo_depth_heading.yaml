# PPO on depth and heading hold (rl-zoo3 style: one block per env id).
# Runner keys: algo, n_timesteps, policy, n_envs, normalize, policy_kwargs, env_kwargs,
# eval_freq, n_eval_episodes, checkpoint_freq, seed, asymmetric; every other key is a
# keyword argument of stable_baselines3.PPO.
Kambara-DepthHeading-v0:
  algo: ppo
  n_timesteps: 200000
  policy: MlpPolicy
  n_envs: 4
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 512
  batch_size: 128
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -1.0}
  eval_freq: 20000
  n_eval_episodes: 3
  checkpoint_freq: 20000
