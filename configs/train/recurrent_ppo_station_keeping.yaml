# Recurrent PPO (sb3-contrib RecurrentPPO, an LSTM policy) on station keeping, for the
# raw `sensors` observation (see recurrent_ppo_depth_heading.yaml; rl-zoo3 --algo
# ppo_lstm). The PPO settings are those of ppo_station_keeping.yaml. With the thesis'
# sensors x and y are unobservable; env_kwargs {sensors: positioning} adds the DVL and
# USBL.
Kambara-StationKeeping-v0:
  n_timesteps: 300000
  policy: MlpLstmPolicy
  n_envs: 4
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 512
  batch_size: 128
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64], lstm_hidden_size=64, enable_critic_lstm=True, activation_fn=nn.Tanh, log_std_init=-1.0)"
  env_kwargs: {sensors: thesis}
kambara:
  algo: recurrent_ppo
  eval_freq: 25000
  n_eval_episodes: 3
  checkpoint_freq: 25000
