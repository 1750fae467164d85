# The PPO of `kambara compare` (depth and heading hold, thesis sensors). Trained twice,
# on truth and on filtered observations; `kambara compare` sets n_timesteps
# (600000 by default, 120000 with --quick).
# The env-id block is an rl-zoo3 hyperparameter block:
#   python -m rl_zoo3.train --algo ppo --env Kambara-DepthHeading-v0 \
#       --gym-packages kambara_env --conf-file configs/train/ppo_compare.yaml
# The `kambara` block holds what only `kambara train` reads (rl-zoo3 reads only the
# env-id block); every key of the env-id block other than rl-zoo3's own (n_timesteps,
# policy, n_envs, normalize, policy_kwargs, env_kwargs) is a keyword argument of
# stable_baselines3.PPO.
Kambara-DepthHeading-v0:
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
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-1.0)"
  env_kwargs: {sensors: thesis}
kambara:
  algo: ppo
  checkpoint_freq: 50000
