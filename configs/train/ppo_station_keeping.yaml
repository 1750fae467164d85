# PPO on station keeping. With the thesis' sensors x and y are unobservable, so the
# filtered estimate of the horizontal position only integrates the model; use
# env_kwargs {sensors: positioning} to add the DVL and USBL.
# An rl-zoo3 hyperparameter file (see ppo_depth_heading.yaml): rl-zoo3 reads the env-id
# block, `kambara train` reads both blocks.
Kambara-StationKeeping-v0:
  n_timesteps: 300000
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
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-1.0)"
  env_kwargs: {sensors: thesis}
kambara:
  algo: ppo
  eval_freq: 25000
  n_eval_episodes: 3
  checkpoint_freq: 25000
