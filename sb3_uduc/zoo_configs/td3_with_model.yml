# TD3WithModel (MBPO on SB3's TD3) hyperparameters, in rl_zoo3's format: `python -m sb3_uduc train --algo
# td3_with_model --env UDUC/WalkerStand-v0 --variant cpu` or TD3WithModel("UDUC/WalkerStand-v0", zoo_variant="cpu").
#
# Only CPU-SIZED entries: the paper (Table 4) gives settings for SAC alone. Model options (ensemble, trainer,
# rollouts, real_ratio) are those of the SAC CPU entries of sac_with_model.yml (see the reasons there), so that
# the learners differ only in their actor-critic update; the agent's settings are TD3's (Fujimoto et al. 2018:
# policy_delay 2, target policy noise 0.2 clipped at 0.5, Gaussian exploration noise 0.1) at the SAC entry's
# size: 2x256 nets, learning rate 3e-4, 10 gradient steps per env step on mostly-model data, batch 256.
# `exploration_noise` is TD3WithModel's: the std of the Gaussian noise on the actor's actions in the env and in
# the model rollouts (TD3's actor is deterministic). `--algo td3` (model-free) reads this file too, without the
# model options; its exploration_noise becomes SB3's action_noise.

UDUC/WalkerStand-v0@cpu: &walker_cpu
  n_timesteps: !!float 2e4
  policy: MlpPolicy
  # --- TD3 agent
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 10
  batch_size: 256
  buffer_size: 100000
  learning_starts: 1000
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  exploration_noise: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"
  # --- dynamics model and rollouts (sac_with_model.yml, UDUC/WalkerStand-v0@cpu)
  model_loss: uduc
  reg_coef: {nll: 0.0, l2: 0.003, fdiv: 10.0, uduc: 0.5}   # tuned (sac_with_model.yml, WalkerStand@cpu)
  ensemble_size: 5
  model_hidden: [200, 200, 200, 200]
  model_lr: !!float 1e-3
  model_batch_size: 256
  model_train_freq: 250
  model_max_steps: 200
  rollouts_per_step: 400
  rollout_schedule: [20, 150, 1, 1]
  epoch_length: 1000
  retain_epochs: 1
  real_ratio: 0.05

# Cart-pole: 100-step episodes (sac_with_model.yml, UDUC/CartpoleBalance-v0@cpu).
UDUC/CartpoleBalance-v0@cpu:
  <<: *walker_cpu
  n_timesteps: !!float 5e3
  learning_starts: 500
  epoch_length: 100
  model_train_freq: 100
  rollouts_per_step: 100
  policy_kwargs: "dict(net_arch=[64, 64])"
  model_hidden: [64, 64]
  reg_coef: {nll: 0.0, l2: 0.01, fdiv: 0.001, uduc: 0.001}

# Smoke-test sized entry for a non-suite env (sac_with_model.yml, Pendulum-v1).
Pendulum-v1:
  n_timesteps: !!float 2e3
  policy: MlpPolicy
  learning_starts: 200
  batch_size: 64
  exploration_noise: 0.1
  policy_kwargs: "dict(net_arch=[64, 64])"
  model_loss: uduc
  reg_coef: 0.01
  ensemble_size: 3
  model_hidden: [64, 64]
  model_batch_size: 64
  model_train_freq: 100
  rollouts_per_step: 20
  rollout_schedule: [1, 5, 1, 3]
