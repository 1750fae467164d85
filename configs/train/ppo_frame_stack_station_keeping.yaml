# PPO with a frame-stacked MLP (the last 4 observations, oldest first, zeros before the
# episode's first): the cheap memory baseline of issue 13; otherwise ppo_station_keeping.yaml.
# frame_stack is rl-zoo3's own key (SB3's VecFrameStack after VecNormalize), so rl-zoo3
# (--algo ppo --conf-file configs/train/ppo_frame_stack_station_keeping.yaml) and `kambara train`
# build the same stacked model; the run records it and `ppo:RUN` stacks alike.
Kambara-StationKeeping-v0:
  n_timesteps: 300000
  policy: MlpPolicy
  frame_stack: 4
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
