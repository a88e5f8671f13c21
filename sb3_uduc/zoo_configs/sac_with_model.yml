# SACWithModel (MBPO + UDUC) hyperparameters, in rl_zoo3's format.
#
# Top-level keys are gymnasium env IDs; values are flat SACWithModel constructor keyword arguments plus
# rl_zoo3's `n_timesteps` and `policy`. `policy_kwargs` is a string, as rl_zoo3 writes it.
#
# * `UDUC/<Task>-v0` (no suffix) = the PAPER's settings (Table 4 + Table 5 regularization coefficients).
#   These are what `SACWithModel("UDUC/<Task>-v0")` uses. They need a GPU: SAC with 2x1024 nets and 20
#   updates per env step does ~6 gradient steps/s on 2 CPU cores (a 2e5-step walker run would take ~180 h).
# * `UDUC/<Task>-v0@cpu` = CPU-SIZED entries: 2x256 nets, 10 SAC updates per env step (`gradient_steps: 10`),
#   2e4 env steps for walker/humanoid (5e3 for the cart-pole). A 20k-step walker run takes tens of minutes on
#   one core, not minutes (measured times: BENCHMARKS.md "Sample efficiency", its "wall min per seed" row).
#   Select them with `variant="cpu"` / `--variant cpu`.
# * Perturbed IDs (UDUC/WalkerWalk-damping5-v0, ...) use the entry of their nominal task.
#
# Table 4 -> SB3 mapping (see docs/learners.md "Zoo configs" for details):
#   actor/critic learning rate -> learning_rate (SB3 uses one rate for both; equal in Table 4)
#   temperature learning rate  -> ent_coef_lr (SACWithModel extension), init temperature -> ent_coef: auto_<v>
#   critic target update rate / frequency -> tau / target_update_interval (counted in gradient steps)
#   sac updates per step -> gradient_steps (train_freq 1), epochs to retain sac buffer -> retain_epochs
#   actor update frequency (4 walker, 1 humanoid) -> actor_update_interval (a FastSAC/SACWithModel extension:
#   the actor and temperature step on every k-th gradient step, counted over the run; SB3's SAC has no such
#   option); critic update frequency 1 is SB3's behaviour.
#   episode length -> epoch_length (the rollout schedule's epoch), model update frequency -> model_train_freq
#   `reg_coef` maps each `model_loss` to its Table 5 coefficient (nll has none), so `model_loss` alone picks
#   the variant: SACWithModel.from_zoo("UDUC/WalkerStand-v0", model_loss="nll") or `--model-loss nll`.
# Not in the paper, from MBPO: real_ratio 0.05, learning_starts 5000 (MBPO's initial random exploration).

UDUC/WalkerStand-v0: &walker_paper
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  # --- SAC agent (Table 4) ---
  learning_rate: !!float 3e-4
  ent_coef: auto_1.0
  ent_coef_lr: !!float 3e-3
  target_entropy: -3.0
  gamma: 0.99
  tau: 0.005
  target_update_interval: 4
  train_freq: 1
  gradient_steps: 20
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 5000
  policy_kwargs: "dict(net_arch=dict(pi=[1024, 1024], qf=[1024, 1024]))"
  actor_update_interval: 4   # Table 4 "actor update frequency"
  # --- dynamics model and rollouts (Table 4) ---
  model_loss: uduc
  reg_coef: {nll: 0.0, l2: 0.1, fdiv: 0.01, uduc: 0.01}   # Table 5, walker_stand
  ensemble_size: 5
  model_hidden: [200, 200, 200, 200]
  model_lr: !!float 3e-4
  model_batch_size: 256
  model_train_freq: 250
  rollouts_per_step: 400
  rollout_schedule: [20, 150, 1, 1]
  epoch_length: 1000
  retain_epochs: 1
  real_ratio: 0.05

UDUC/WalkerWalk-v0:
  <<: *walker_paper
  reg_coef: {nll: 0.0, l2: 0.01, fdiv: 0.001, uduc: 0.001}   # Table 5, walker_walk

UDUC/HumanoidWalk-v0: &humanoid_paper
  <<: *walker_paper
  learning_rate: !!float 1e-4
  ent_coef_lr: !!float 1e-4
  target_entropy: -1.0
  actor_update_interval: 1   # Table 4
  ensemble_size: 7
  rollout_schedule: [20, 300, 1, 25]
  retain_epochs: 5
  reg_coef: {nll: 0.0, l2: 0.01, fdiv: 0.0001, uduc: 0.001}   # Table 5, humanoid_walk

# ---------------------------------------------------------------------------------------------------------
# CPU-sized entries (not the paper's settings): a real MBPO at a size that runs on one CPU core — 2x256 SAC
# nets, 10 SAC updates per env step on mostly-model data, 2e4 env steps. Reasons, value by value (numbers in
# BENCHMARKS.md, "Sample efficiency" and "Model quality"):
#   gradient_steps 10: MBPO's gain comes from many cheap updates on model data (paper: 20); 10 is the most
#     that fits a 2e4-step run in well under an hour on one core with the fast SAC update (2e5 updates).
#   target_update_interval 1: SB3 counts it inside one train() call; Polyak with tau 0.005 after every update
#     (MBPO's and SB3's default).
#   learning_starts 1000: 1000 uniformly random steps (one episode) before the first model fit; MBPO's 5000
#     would spend a quarter of a 2e4-step budget on random actions.
#   model_max_steps 200, model_lr 1e-3: warm-started model updates capped at 200 gradient steps reach held-out
#     R^2 within ~0.02 of the same model trained to convergence on walker_stand data (model_quality.py) at
#     ~2-5 s per update, a small share of the run; standardized targets (the trainer's default
#     target_normalization) are what make 200 steps enough.
#   real_ratio 0.05, rollout length 1: MBPO's and Table 4's values, kept after measuring alternatives
#     (benchmarks/mbpo_settings.py, 10k steps, nll): real_ratio 0.2 was no better on either seed, 0.5 better on
#     one seed of two, rollout length 1 -> 5 worse; none helped on every seed.
#   model_train_freq 250, rollouts_per_step 400, retain_epochs 1: MBPO's and Table 4's values, kept.
#   actor_update_interval 1, no LayerNorm, no resets: each of Table 4's actor interval 4 (alone and paying for
#     20 critic updates per env step), LayerNorm in the critics (and the actor) and SR-SAC resets every 5k steps
#     was screened against this entry on seeds 0-2 at 10k steps (BENCHMARKS.md, "The learner's candidates")
#     and none improved both the median and the worst seed.

UDUC/WalkerStand-v0@cpu: &walker_cpu
  <<: *walker_paper
  n_timesteps: !!float 2e4
  gradient_steps: 10
  target_update_interval: 1
  learning_starts: 1000
  buffer_size: 100000
  policy_kwargs: "dict(net_arch=[256, 256])"
  actor_update_interval: 1   # not Table 4's 4: screened, no gain (see the reasons above)
  model_max_steps: 200
  model_lr: !!float 1e-3
  # uduc 0.5: the paper's protocol at our scale (`python -m sb3_uduc tune-reg`, RESULTS.md "The regularizers
  # must act"): Table 5's 0.01 gives NLL's ensemble; 0.5 is the largest coefficient the model-level screen keeps
  # (nominal R2 within 0.02 of NLL's, disagreement 1.29x) and its nominal return is not below MBPO's beyond
  # the seed noise (seeds 0-2: 813 / 842 / 499 vs 971 / 138 / 686). fdiv 10: the same protocol; Table 5's 0.01
  # and 1 give NLL's ensemble, 10 is the largest kept (R2 -0.009, disagreement 1.06x; 100 degrades the fit),
  # seeds 0-2: 526 / 528 / 786 vs MBPO's 971 / 138 / 686 (interval of the mean difference [-446, +390]).
  # l2 3e-3: the same protocol; Table 5's 0.1 collapses the model (R2 -0.002), 1e-3 is inert, 3e-3 the largest
  # kept (R2 -0.018, disagreement 0.98x: it pulls the members together; 5e-3 degrades the fit), seeds 0-2:
  # 702 / 665 / 931 vs MBPO's 971 / 138 / 686 (interval of the mean difference [-270, +527]).
  # uduc_tau stays 1 (the default): tau 0.5 spreads the members more (1.97x) but its policies were less robust
  # than tau 1's on every parameter (paired Robust-AUC -0.14 to -0.26, seeds 0-2) and lower on nominal.
  reg_coef: {nll: 0.0, l2: 0.003, fdiv: 10.0, uduc: 0.5}

UDUC/WalkerWalk-v0@cpu:
  <<: *walker_cpu
  n_timesteps: !!float 2e4
  # uduc 0.5: on transitions of MBPO's walking policy, Table 5's 0.001 gives NLL's ensemble; 0.5 is the largest
  # coefficient the model-level screen keeps (nominal R2 -0.001, disagreement 1.33x; 1.0 degrades the fit), as
  # on walker_stand, and its nominal return is not below MBPO's beyond the seed noise (`tune-reg`, seeds 0-2
  # imported from the sample-efficiency benchmark's walker_walk runs: 405 / 151 / 449 vs MBPO's 520 / 106 / 375,
  # interval of the mean difference [-115, +75]).
  # l2 5e-3: the same protocol; Table 5's 1e-2 degrades the nominal fit here (R2 -0.032), 3e-3 is inert, 5e-3 the
  # largest kept (R2 -0.015 and -0.009 on two data sets, disagreement 0.98x / 1.00x, best member 1.03-1.12x),
  # seeds 0-2: 271 / 388 / 434 vs MBPO's 520 / 106 / 375 (interval of the mean difference [-249, +282]).
  # fdiv 30: the same protocol; Table 5's 1e-3 gives NLL's ensemble, 10 is inert on a second data set (2 fit
  # seeds), 30 the largest kept (R2 -0.019, disagreement 1.06x; 100 degrades the fit, R2 -0.073), seeds 0-1:
  # 110 / 357 vs MBPO's 520 / 106 (interval of the mean difference [-410, +250]).
  reg_coef: {nll: 0.0, l2: 0.005, fdiv: 30.0, uduc: 0.5}

UDUC/HumanoidWalk-v0@cpu:
  <<: *walker_cpu
  n_timesteps: !!float 2e4
  learning_rate: !!float 1e-4
  ent_coef_lr: !!float 1e-4
  target_entropy: -1.0
  actor_update_interval: 1   # Table 4
  ensemble_size: 7
  rollout_schedule: [5, 20, 1, 5]   # shortened schedule: the run has 20 epochs, not 200
  retain_epochs: 5
  rollouts_per_step: 100            # 5 epochs x 5 steps x 100 x 1000 = 2.5e6 synthetic transitions max
  reg_coef: {nll: 0.0, l2: 0.01, fdiv: 0.0001, uduc: 0.001}

# Domain randomization (DR): the sweep's sac-dr / nll-dr / uduc-dr and `train --randomize` use the entries of
# this file unchanged (the same entry as sac / nll / uduc: DR needs no new hyperparameter). The training ranges
# are deliberately NOT a key of these entries: rl_zoo3 and SACWithModel("UDUC/...", zoo_variant=...) read an
# entry as constructor arguments and build the env from its ID, so such a key would either be refused or be
# silently ignored (training on the nominal env). Choose them with `train --randomize narrow|wide|P=LO:HI[:log]`,
# the sweep's `dr_ranges` (`eval --dr-ranges`, or `dr_ranges:` in a sweep config .yml) or, from Python,
# `make_env(env_id, randomize=...)`; the named ranges are in sb3_uduc/evaluation/dr.py.

# Cart-pole (the paper drives it with CEM-MPC, not SAC): a small CPU entry, 100-step episodes.
UDUC/CartpoleBalance-v0@cpu:
  <<: *walker_cpu
  n_timesteps: !!float 5e3
  target_entropy: -1.0
  learning_starts: 500
  epoch_length: 100
  model_train_freq: 100
  rollouts_per_step: 100
  policy_kwargs: "dict(net_arch=[64, 64])"
  model_hidden: [64, 64]
  reg_coef: {nll: 0.0, l2: 0.01, fdiv: 0.001, uduc: 0.001}

# Smoke-test sized entry for a non-suite env (also what the rl_zoo3 launcher test runs).
Pendulum-v1:
  n_timesteps: !!float 2e3
  policy: MlpPolicy
  learning_starts: 200
  batch_size: 64
  policy_kwargs: "dict(net_arch=[64, 64])"
  model_loss: uduc
  reg_coef: 0.01
  ensemble_size: 3
  model_hidden: [64, 64]
  model_batch_size: 64
  model_train_freq: 100
  rollouts_per_step: 20
  rollout_schedule: [1, 5, 1, 3]
  epoch_length: 200
  retain_epochs: 1
  real_ratio: 0.05
