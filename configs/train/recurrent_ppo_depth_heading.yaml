# Recurrent PPO (sb3-contrib RecurrentPPO, an LSTM policy) on depth and heading hold: the
# memory-based agent of issue 13, meant for the raw `sensors` observation, where the LSTM
# has to do the filtering itself. An rl-zoo3 hyperparameter file, where the algorithm is
# called ppo_lstm (python -m rl_zoo3.train --algo ppo_lstm --env Kambara-DepthHeading-v0
# --gym-packages kambara_env --conf-file configs/train/recurrent_ppo_depth_heading.yaml);
# its keys other than rl-zoo3's own are keyword arguments of sb3_contrib.RecurrentPPO
# (batch_size counts steps; the minibatches are whole sequences). The PPO settings are
# those of ppo_depth_heading.yaml; the policy puts one 64-unit LSTM (actor and critic
# each) before a 64-unit layer. `kambara train` reads the `kambara` block too, and trains
# MlpLstmPolicy segment-wise (agents/recurrent.py: the same recurrence with one LSTM call
# between episode starts instead of one per time step; 4.6x less update time, README).
Kambara-DepthHeading-v0:
  n_timesteps: 200000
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
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64], lstm_hidden_size=64, enable_critic_lstm=True, activation_fn=nn.Tanh, log_std_init=-1.0)"
kambara:
  algo: recurrent_ppo
  eval_freq: 20000
  n_eval_episodes: 3
  checkpoint_freq: 20000
