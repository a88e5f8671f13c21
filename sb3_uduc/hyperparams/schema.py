"""The hyperparameter schema (:data:`HYPERPARAMETERS`: every known option and what it accepts) and
:func:`validate_hyperparams`, which checks and converts a mapping of them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sb3_uduc.hyperparams.conversion import Reject
from sb3_uduc.hyperparams.option_checks import (
    SAC_POLICIES,
    check_action_noise,
    check_class,
    check_device,
    check_ent_coef,
    check_learning_rate,
    check_model_hidden,
    check_model_loss,
    check_n_threads,
    check_path,
    check_policy,
    check_policy_kwargs,
    check_reg_coef,
    check_rollout_schedule,
    check_target_entropy,
    check_termination_fn,
    check_train_freq,
)
from sb3_uduc.hyperparams.problems import HyperparameterError, Problem
from sb3_uduc.hyperparams.spec import (
    HyperparameterSpec,
    bool_spec,
    float_spec,
    int_spec,
    mapping_spec,
    option_spec,
)

__all__ = ["HYPERPARAMETERS", "validate_hyperparams"]

_POSITIVE_INT = int_spec(1)

#: The known hyperparameters: the constructor arguments of SB3's SAC and TD3 and sb3-contrib's TQC and CrossQ,
#: the model options (:data:`sb3_uduc.model_based.COMMON_MODEL_DEFAULTS` and the learner-specific ones),
#: FastSAC's extras, and the zoo keys ``policy`` and ``n_timesteps``. Other keys are left to the callers'
#: unknown-key checks.
HYPERPARAMETERS: dict[str, HyperparameterSpec] = {
    # --- zoo meta keys
    "policy": option_spec(f"a policy name ({', '.join(SAC_POLICIES)}) or a policy class", check_policy),
    "n_timesteps": int_spec(1, none=True, none_means="the zoo entry's / learn()'s default"),
    # --- SB3 SAC
    "learning_rate": option_spec(
        "a number > 0 or a schedule callable (progress_remaining -> rate)", check_learning_rate
    ),
    "buffer_size": _POSITIVE_INT,
    "learning_starts": int_spec(0),
    "batch_size": _POSITIVE_INT,
    "tau": float_spec(0.0, 1.0, lo_open=True),
    "gamma": float_spec(0.0, 1.0),
    "train_freq": option_spec("an integer >= 1, or a pair [n >= 1, 'step' | 'episode']", check_train_freq),
    "gradient_steps": int_spec(1, also=(-1,), also_means="as many as env steps collected"),
    "action_noise": option_spec("an ActionNoise instance", check_action_noise, none=True),
    "replay_buffer_class": option_spec("a replay buffer class", check_class, none=True),
    "replay_buffer_kwargs": mapping_spec(),
    "optimize_memory_usage": bool_spec(),
    "n_steps": _POSITIVE_INT,
    "ent_coef": option_spec(
        "a number > 0, 'auto' or 'auto_<initial value > 0>' (e.g. 'auto_1.0')", check_ent_coef
    ),
    "target_update_interval": _POSITIVE_INT,
    "target_entropy": option_spec("'auto' or a number", check_target_entropy),
    "use_sde": bool_spec(),
    "sde_sample_freq": int_spec(1, also=(-1,), also_means="only at the start of each rollout"),
    "use_sde_at_warmup": bool_spec(),
    "stats_window_size": _POSITIVE_INT,
    "tensorboard_log": option_spec("a folder path", check_path, none=True),
    "policy_kwargs": option_spec(
        "a dict, or a string like 'dict(net_arch=[256, 256])' that evaluates to one",
        check_policy_kwargs,
        none=True,
    ),
    "verbose": int_spec(0),
    "seed": int_spec(0, none=True),
    "device": option_spec("a torch device ('auto', 'cpu', 'cuda', 'cuda:0', ...)", check_device),
    # --- TD3 / CrossQ / TQC
    "policy_delay": _POSITIVE_INT,
    "target_policy_noise": float_spec(0.0),
    "target_noise_clip": float_spec(0.0),
    "top_quantiles_to_drop_per_net": int_spec(0),
    # --- FastSAC / SACWithModel extras
    "ent_coef_lr": float_spec(0.0, lo_open=True, none=True, none_means="use learning_rate"),
    "fast_update": bool_spec(),
    "actor_update_interval": _POSITIVE_INT,
    "reset_interval": int_spec(1, none=True, none_means="never"),
    "n_threads": option_spec(
        "'auto' or an integer >= 1", check_n_threads, none=True, none_means="leave torch's"
    ),
    "exploration_noise": float_spec(0.0, none=True, none_means="no exploration noise"),
    # --- SACWithModel model options
    "model_loss": option_spec("a model loss name (valid choices: nll, l2, fdiv, uduc)", check_model_loss),
    "ensemble_size": _POSITIVE_INT,
    "model_hidden": option_spec(
        "a list of positive integers (hidden layer widths, e.g. [200, 200])", check_model_hidden
    ),
    "model_lr": float_spec(0.0, lo_open=True),
    "model_batch_size": _POSITIVE_INT,
    "model_train_freq": _POSITIVE_INT,
    "model_max_epochs": int_spec(1, none=True, none_means="holdout early stopping only"),
    "model_max_steps": int_spec(1, none=True, none_means="no cap"),
    "rollouts_per_step": _POSITIVE_INT,
    "rollout_schedule": option_spec(
        "4 numbers [epoch_a, epoch_b, len_a, len_b] with epoch_a <= epoch_b and lengths >= 1",
        check_rollout_schedule,
    ),
    "epoch_length": _POSITIVE_INT,
    "real_ratio": float_spec(0.0, 1.0),
    "retain_epochs": float_spec(0.0, lo_open=True),
    "synthetic_buffer_size": int_spec(1, none=True, none_means="the retain_epochs rule"),
    "reg_coef": option_spec(
        "a number >= 0 or a mapping {loss: number >= 0} (losses nll, l2, fdiv, uduc)",
        check_reg_coef,
        none=True,
        none_means="Table 5",
    ),
    "uduc_tau": float_spec(0.0, lo_open=True),
    "target_rho": float_spec(0.0, 1.0, none=True, none_means="the trainer's default"),
    "self_regularization": bool_spec(),
    "rollout_use_target": bool_spec(),
    "rollout_deterministic": bool_spec(),
    "rollout_bound_margin": float_spec(0.0, none=True, none_means="cut only non-finite predictions"),
    "termination_fn": option_spec(
        "'auto' or a callable fn(next_obs) -> bool[N]", check_termination_fn, none=True
    ),
    "model_kwargs": mapping_spec(),
    "trainer_kwargs": mapping_spec(),
}


def validate_hyperparams(
    kwargs: Mapping[str, Any], where: str = "keyword argument", convert: bool = True
) -> dict[str, Any]:
    """Check every known hyperparameter of ``kwargs`` and return a converted copy.

    Conversions (only with ``convert``): numeric strings -> numbers (``"1e-3"`` -> ``0.001``, ``"256"`` ->
    ``256``), integral floats -> ints for integer options (``1e6`` -> ``1000000``), ``train_freq`` lists ->
    tuples, ``policy_kwargs`` strings evaluated (:func:`sb3_uduc.config.parse_policy_kwargs`). Booleans are never
    numbers. Keys not in :data:`HYPERPARAMETERS` are copied unchanged (the callers check unknown keys).

    :param kwargs: hyperparameters by name
    :param where: where they came from, for the message (``"zoo entry UDUC/WalkerStand-v0@cpu in FILE"``,
        ``"--hyperparams"``, ``"SACWithModel keyword argument"``)
    :param convert: apply the conversions above; ``False`` refuses values that would need one
    :return: a new dict with the same keys
    :raises HyperparameterError: (a ``ValueError``) naming every invalid key, its value and what it accepts
    """
    out = dict(kwargs)
    problems: list[Problem] = []
    for key, value in kwargs.items():
        spec = HYPERPARAMETERS.get(key)
        if spec is None:
            continue
        try:
            out[key] = spec.check(value, convert)
        except Reject as rej:
            problems.append(Problem(key, value, spec.expected, rej.detail))
    if problems:
        raise HyperparameterError(problems, where)
    return out
