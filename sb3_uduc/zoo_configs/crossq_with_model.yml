# CrossQWithModel (MBPO on sb3-contrib's CrossQ; the [contrib] extra) hyperparameters, in rl_zoo3's format:
# `python -m sb3_uduc train --algo crossq_with_model --env UDUC/WalkerStand-v0 --variant cpu` or
# CrossQWithModel("UDUC/WalkerStand-v0", zoo_variant="cpu").
#
# Only CPU-SIZED entries: the paper (Table 4) gives settings for SAC alone. Model options (ensemble, trainer,
# rollouts, real_ratio) are those of the SAC CPU entries of sac_with_model.yml (see the reasons there). The
# agent's settings are CrossQ's (Bhatt et al. 2024, sb3-contrib's defaults: learning rate 1e-3 with Adam
# beta1 0.5, policy_delay 3, no target networks, batch-renormalized critics, automatic temperature), except:
#   net_arch 2x256 for the critics too (CrossQ's default 2x1024 critics cost ~10x more per update on a CPU);
#   gradient_steps 10, as the other learners' CPU entries (CrossQ alone is designed for 1: without target
#     networks it does not need more; here the updates run on mostly-model data);
#   target_entropy as the SAC entry (Table 4: -3 for walker).
# `--algo crossq` (model-free) reads this file too, without the model options.

UDUC/WalkerStand-v0@cpu: &walker_cpu
  n_timesteps: !!float 2e4
  policy: MlpPolicy
  # --- CrossQ agent
  learning_rate: !!float 1e-3
  ent_coef: auto_1.0
  target_entropy: -3.0
  gamma: 0.99
  policy_delay: 3
  train_freq: 1
  gradient_steps: 10
  batch_size: 256
  buffer_size: 100000
  learning_starts: 1000
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]))"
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
  target_entropy: -1.0
  learning_starts: 500
  epoch_length: 100
  model_train_freq: 100
  rollouts_per_step: 100
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[64, 64]))"
  model_hidden: [64, 64]
  reg_coef: {nll: 0.0, l2: 0.01, fdiv: 0.001, uduc: 0.001}

# Smoke-test sized entry for a non-suite env (sac_with_model.yml, Pendulum-v1).
Pendulum-v1:
  n_timesteps: !!float 2e3
  policy: MlpPolicy
  learning_starts: 200
  batch_size: 64
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[64, 64]))"
  model_loss: uduc
  reg_coef: 0.01
  ensemble_size: 3
  model_hidden: [64, 64]
  model_batch_size: 64
  model_train_freq: 100
  rollouts_per_step: 20
  rollout_schedule: [1, 5, 1, 3]
