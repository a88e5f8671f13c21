"""What a ``train`` run trains: the learner of ``--algo``, its resolved hyperparameters and the training env."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_uduc.train.arguments import ALGOS

__all__ = ["build_train_env", "learner_of_algo", "randomize_ranges", "resolve_hyperparams"]


def learner_of_algo(algo: str) -> tuple[Any, bool]:
    """The learner of an ``--algo`` choice.

    :param algo: one of :data:`~sb3_uduc.train.arguments.ALGOS`
    :return: ``(its :class:`~sb3_uduc.learners.Learner`, whether it is the model-based version)``
    :raises ValueError: for an unknown ``algo``
    """
    from sb3_uduc.learners import get_learner, learner_of_zoo_name

    if algo not in ALGOS:
        raise ValueError(f"unknown --algo {algo!r}; valid choices: {', '.join(ALGOS)}")
    if algo.endswith("_with_model"):
        return learner_of_zoo_name(algo), True
    return get_learner(algo), False


def resolve_hyperparams(
    env_id: str,
    conf: str | Path | None,
    variant: str | None,
    algo: str = "sac_with_model",
    overrides: Mapping[str, Any] | None = None,
) -> tuple[dict[str, Any], int | None]:
    """Constructor kwargs for ``algo`` from a zoo entry plus overrides.

    :param env_id: training env ID
    :param conf: zoo YAML (``None``: the learner's bundled one)
    :param variant: entry variant (``None``/``"paper"``, ``"cpu"``, ...)
    :param algo: an ``--algo`` choice (:data:`ALGOS`): a model-based learner (``"sac_with_model"``, ...) or
        a model-free one (``"sac"``, ...: keeps only the keyword arguments that algorithm accepts)
    :param overrides: applied last, checked and converted like the YAML values
        (:func:`sb3_uduc.hyperparams.validate_hyperparams`: ``policy_kwargs`` strings are evaluated, numeric
        strings become numbers)
    :return: ``(kwargs including "policy", n_timesteps or None)``
    :raises ValueError: for an unknown algo, an unknown override, an invalid value
        (:class:`~sb3_uduc.hyperparams.HyperparameterError`) or a model option with a model-free algo
    :raises ImportError: for ``tqc*`` / ``crossq*`` without sb3-contrib (the message names the extra)
    """
    from sb3_uduc.config import load_zoo_config
    from sb3_uduc.hyperparams.schema import validate_hyperparams

    learner, model_based = learner_of_algo(algo)
    model_cls = learner.model_based_class()
    cfg = load_zoo_config(env_id, conf=conf, variant=variant, algo=learner.zoo_name)
    overrides = dict(overrides or {})
    model_cls.check_kwargs({k: v for k, v in overrides.items() if k not in ("policy", "n_timesteps")})
    overrides = validate_hyperparams(overrides, where="hyperparameter overrides")
    free_names = {*learner.model_free_kwarg_names(), "policy", "n_timesteps"}
    if not model_based:
        model_only = sorted(set(overrides) - free_names)
        if model_only:
            origin = "Stable-Baselines3" if not learner.contrib else "sb3-contrib"
            raise ValueError(
                f"--algo {algo} ({origin}'s {learner.label}, no dynamics model) does not take "
                f"{', '.join(map(repr, model_only))}: {model_cls.__name__} option(s), use --algo {learner.zoo_name}"
            )
    cfg.update(overrides)
    n_timesteps = cfg.pop("n_timesteps", None)
    kwargs: dict[str, Any] = {"policy": cfg.pop("policy", "MlpPolicy"), **cfg}
    if not model_based:  # the same entry's agent settings; its model options are dropped
        kwargs = learner.model_free_options(kwargs, keep=("policy",))
    return kwargs, None if n_timesteps is None else int(n_timesteps)


def randomize_ranges(env_id: str, items: Sequence[str] | None) -> dict[str, list[Any]] | None:
    """``--randomize`` items -> the resolved DR ranges (``None`` without the option), checked before any run
    folder or env exists.

    :param env_id: the ``--env`` (a suite ID)
    :param items: the ``--randomize`` items (``None`` or empty: no domain randomization)
    :return: parameter name -> ``[lo, hi, distribution]``, or None
    :raises ValueError: for an env that is not a suite ID or a bad range
    """
    if not items:
        return None
    from sb3_uduc.envs import EnvSpecError, parse_env_id
    from sb3_uduc.envs.randomized.dr_ranges import parse_dr_items, resolve_dr_ranges

    try:
        task, fixed = parse_env_id(env_id)
    except EnvSpecError as exc:
        raise ValueError(
            f"--randomize needs a suite env ID (UDUC/WalkerStand-v0, UDUC/CartpoleBalance-v0, ...), got --env "
            f"{env_id!r}: {exc}"
        ) from None
    return resolve_dr_ranges(task, parse_dr_items(items), fixed=fixed, where="--randomize")


def build_train_env(env_id: str, dr_ranges: Mapping[str, Sequence[Any]] | None) -> Any:
    """The training env: ``env_id``, randomized over ``dr_ranges`` when given.

    :param env_id: the env ID
    :param dr_ranges: parameter name -> ``(lo, hi[, distribution])`` (``None``: no domain randomization)
    :return: the env
    """
    from sb3_uduc.envs import make_env

    if dr_ranges:
        return make_env(env_id, randomize={k: tuple(v) for k, v in dr_ranges.items()})
    return make_env(env_id)
