"""The hyperparameter schema (:data:`HYPERPARAMETERS`: every known option and what it accepts) and
:func:`validate_hyperparams`, which checks and converts a mapping of them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sb3_uduc.hyperparams.conversion import Reject
from sb3_uduc.hyperparams.model_options import LEARNER_OPTION_SPECS, MODEL_OPTION_SPECS, check_model_options
from sb3_uduc.hyperparams.option_checks import (
    SAC_POLICIES,
    check_action_noise,
    check_class,
    check_device,
    check_ent_coef,
    check_learning_rate,
    check_path,
    check_policy,
    check_policy_kwargs,
    check_target_entropy,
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
#: the model options and the learner-specific ones (:mod:`sb3_uduc.hyperparams.model_options`), and the zoo keys ``policy`` and ``n_timesteps``. Other keys are left to the callers'
#: unknown-key checks.
HYPERPARAMETERS: dict[str, HyperparameterSpec] = {
    # --- zoo meta keys
    "policy": option_spec(f"a policy name ({', '.join(SAC_POLICIES)}) or a policy class", check_policy),
    "n_timesteps": MODEL_OPTION_SPECS["n_timesteps"],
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
    # --- the learner-specific options, the model options (defined once, in model_options.py) and their set
    **LEARNER_OPTION_SPECS,
    **{k: v for k, v in MODEL_OPTION_SPECS.items() if k != "n_timesteps"},
    "model_options": option_spec(
        "a ModelOptions or a mapping of model options", check_model_options, none=True, none_means="none"
    ),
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
