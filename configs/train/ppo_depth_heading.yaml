# PPO on depth and heading hold. The env-id block is an rl-zoo3 hyperparameter block
# (python -m rl_zoo3.train --algo ppo --env Kambara-DepthHeading-v0 --gym-packages
# kambara_env --conf-file configs/train/ppo_depth_heading.yaml); its keys other than
# rl-zoo3's own (n_timesteps, policy, n_envs, normalize, policy_kwargs, env_kwargs) are
# keyword arguments of stable_baselines3.PPO. The `kambara` block holds what only
# `kambara train` reads: algo, eval_freq, n_eval_episodes, checkpoint_freq, seed,
# asymmetric (rl-zoo3 reads only the env-id block).
Kambara-DepthHeading-v0:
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
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-1.0)"
kambara:
  algo: ppo
  eval_freq: 20000
  n_eval_episodes: 3
  checkpoint_freq: 20000
