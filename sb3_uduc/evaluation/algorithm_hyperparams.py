"""The constructor keyword arguments and training length of each algorithm of a sweep.

Hyperparameters come from the learner's zoo config (:func:`sb3_uduc.config.load_zoo_config`,
:func:`zoo_entry`), then the algorithm's fixed keyword arguments
(:attr:`~sb3_uduc.evaluation.algorithms.AlgorithmSpec.fixed_kwargs`), then the sweep's overrides
(``--hyperparams``): :func:`resolve_hyperparams`. The model-free references get the same entry with the
model-specific keys removed (only the keyword arguments of :meth:`sb3_uduc.fast_sac.FastSAC.valid_kwargs`, or
of the learner's model-free class, are kept), so that all share the actor/critic settings.
:func:`check_overrides` refuses overrides that no algorithm of the sweep takes, or that the sweep sets itself
(:data:`SWEEP_OWNED_KWARGS`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sb3_uduc.evaluation.algorithms import ALGORITHMS, get_algorithm

__all__ = [
    "FALLBACK_SAC_KWARGS",
    "SWEEP_OWNED_KWARGS",
    "check_overrides",
    "override_keys",
    "resolve_hyperparams",
    "zoo_entry",
]

#: SAC settings used when no zoo config can be loaded for an environment (e.g. ``Pendulum-v1``) or the
#: zoo loader is not installed: small networks, suitable for short smoke runs only.
FALLBACK_SAC_KWARGS: dict[str, Any] = {
    "policy": "MlpPolicy",
    "learning_starts": 100,
    "batch_size": 64,
    "policy_kwargs": {"net_arch": [64, 64]},
}

# rl-zoo keys that are not constructor arguments of the algorithm
_ZOO_ONLY_KEYS = (
    "n_timesteps",
    "env_wrapper",
    "normalize",
    "n_envs",
    "frame_stack",
    "callback",
    "vec_env_wrapper",
)


#: Constructor arguments that the sweep sets itself (``--hyperparams`` may not): name -> what to use instead.
SWEEP_OWNED_KWARGS: dict[str, str] = {
    "seed": "the training seeds are --seeds / --seed-offset",
    "verbose": "set by the sweep",
    "device": "cells run on the CPU",
    "n_timesteps": "use --timesteps",
    "zoo_variant": "use --variant",
    "zoo_conf": "the sweep reads the bundled zoo config",
    "_init_setup_model": "internal",
}


def override_keys(algo: str) -> list[str]:
    """The hyperparameters ``--hyperparams`` may set for one algorithm.

    :param algo: registry name
    :return: sorted names (``policy`` and the class's constructor arguments, less :data:`SWEEP_OWNED_KWARGS`
        and the algorithm's fixed keyword arguments)
    :raises ImportError: for a TQC / CrossQ algorithm without sb3-contrib
    """
    spec = get_algorithm(algo)
    return sorted(spec.kwarg_names() - set(SWEEP_OWNED_KWARGS) - set(spec.fixed_kwargs))


def check_overrides(overrides: Mapping[str, Any], algos: Sequence[str] | None = None) -> None:
    """Refuse ``--hyperparams`` keys that no algorithm of the sweep takes (one error, with close matches).

    A key that only some of ``algos`` take (e.g. ``ensemble_size`` in a sweep of ``nll`` and ``sac``) is
    accepted: it applies to those (see :func:`resolve_hyperparams`).

    A key fixed by some algorithm's name but taken by another of ``algos`` (``gradient_steps``: fixed to 1 by
    ``sac``, taken by ``nll`` and ``sac-utd``) applies to the algorithms that take it.

    :param overrides: the overrides
    :param algos: the sweep's algorithms (default: all registered ones whose packages are installed)
    :raises ImportError: when one of ``algos`` needs sb3-contrib and it is not installed
    :raises ValueError: for a key set by the sweep itself, a key fixed by an algorithm's name that no algorithm
        of ``algos`` takes otherwise (``model_loss``), a key unknown to every registered algorithm, or one that
        none of ``algos`` takes
    """
    requested = None if algos is None else [get_algorithm(a).name for a in algos]
    owned = [k for k in overrides if k in SWEEP_OWNED_KWARGS]
    if owned:
        raise ValueError(
            "hyperparameter(s) set by the sweep itself: "
            + "; ".join(f"{k!r} ({SWEEP_OWNED_KWARGS[k]})" for k in owned)
        )
    every: dict[str, set[str]] = {}
    for a in ALGORITHMS:
        try:
            every[a] = set(override_keys(a))
        except ImportError:  # sb3-contrib is not installed: an error only when the sweep uses the algorithm
            if requested is not None and a in requested:
                raise
    names = list(every) if requested is None else requested
    fixed_owners = list(every)
    taken = set().union(*(every[a] for a in names))
    fixed = {
        k: [a for a in fixed_owners if k in ALGORITHMS[a].fixed_kwargs] for k in overrides if k not in taken
    }
    fixed = {k: v for k, v in fixed.items() if v}
    if fixed:
        details = "; ".join(
            f"{k!r} is fixed by the algorithm name ("
            + ", ".join(f"{a}: {ALGORITHMS[a].fixed_kwargs[k]!r}" for a in owners)
            + ")"
            for k, owners in fixed.items()
        )
        raise ValueError(f"{details}; choose the variants with --algos")
    from sb3_uduc.config import describe_unknown

    known = set().union(*every.values())
    unknown = sorted(set(overrides) - known)
    sweep_keys = sorted(set().union(*(every[a] for a in names)))
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {describe_unknown(unknown, sweep_keys)}; valid for "
            f"{', '.join(names)}: {', '.join(sweep_keys)}"
        )
    unused = sorted(set(overrides) - set(sweep_keys))
    if unused:
        takers = sorted({a for a in every for k in unused if k in every[a]}, key=list(ALGORITHMS).index)
        raise ValueError(
            f"hyperparameter(s) {', '.join(map(repr, unused))} apply to none of this sweep's algorithms "
            f"({', '.join(names)}); they are options of {', '.join(takers)}"
        )


def zoo_entry(env_id: str, variant: str | None, algo: str = "sac_with_model") -> dict[str, Any] | None:
    """The zoo entry for an environment (a fresh dict), or ``None`` when there is none.

    :param env_id: environment ID (perturbed suite IDs use their nominal entry)
    :param variant: zoo variant; ``None`` = the un-suffixed (paper) entry
    :param algo: whose zoo config (:attr:`~sb3_uduc.evaluation.algorithms.AlgorithmSpec.zoo_name`: ``sac_with_model``, ``td3_with_model``, ...)
    :return: the entry, or ``None`` when the file has no entry for ``env_id`` and ``variant`` is ``None``
    :raises ValueError: when a named ``variant`` does not exist
    """
    try:
        from sb3_uduc.config import load_zoo_config
    except ImportError:
        return None
    try:
        return dict(load_zoo_config(env_id, conf=None, variant=variant, algo=algo))
    except (KeyError, FileNotFoundError) as exc:
        if variant is not None:
            # A named variant that does not exist is a user error, not something to paper over.
            raise ValueError(f"no zoo config variant {variant!r} for {env_id}: {exc}") from exc
        return None


def resolve_hyperparams(
    algo: str,
    env_id: str,
    variant: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    timesteps: int | None = None,
) -> tuple[dict[str, Any], int]:
    """Constructor keyword arguments and training length for one algorithm on one environment.

    :param algo: registry name
    :param env_id: nominal training environment ID (the zoo key)
    :param variant: zoo config variant (e.g. ``"paper"``); ``None`` = the un-suffixed (paper) entry (the presets name ``"cpu"`` or ``"paper"`` explicitly)
    :param overrides: keyword arguments applied last (``--hyperparams``), checked and converted by
        :func:`sb3_uduc.hyperparams.validate_hyperparams`; a key this algorithm does not take but another
        registered one does (a model option for ``sac``) is skipped, an unknown key is refused
        (:func:`check_overrides`)
    :param timesteps: training steps; ``None`` = the zoo entry's ``n_timesteps``
    :return: ``(kwargs, n_timesteps)``; ``kwargs`` includes ``policy`` and is JSON-serializable
    :raises ValueError: when no training length is known or an override is not accepted
    """
    from sb3_uduc.hyperparams import validate_hyperparams

    spec = get_algorithm(algo)
    overrides = dict(overrides or {})
    check_overrides(overrides)
    overrides = validate_hyperparams(overrides, where="hyperparameter overrides")
    zoo = zoo_entry(env_id, variant, spec.zoo_name)
    if zoo is None:
        if spec.model_based:
            cls = spec.class_path.partition(":")[2]
            raise ValueError(
                f"no zoo config for {env_id!r}; {spec.name!r} ({cls}) needs one "
                "(plain 'sac' falls back to small built-in settings)"
            )
        zoo = dict(FALLBACK_SAC_KWARGS)
    n_timesteps = zoo.pop("n_timesteps", None)
    for key in _ZOO_ONLY_KEYS:
        zoo.pop(key, None)
    kwargs: dict[str, Any] = {"policy": "MlpPolicy", **zoo, **dict(spec.fixed_kwargs)}
    if not spec.model_based:
        allowed = spec.kwarg_names()
        kwargs = {k: v for k, v in kwargs.items() if k in allowed}
    accepted = set(override_keys(spec.name))
    for key, value in overrides.items():
        if key in accepted:  # else an option of another algorithm (a model option for plain SAC)
            kwargs[key] = value
    if timesteps is not None:
        n_timesteps = timesteps
    if n_timesteps is None:
        raise ValueError(f"no training length for {algo!r} on {env_id!r}: pass --timesteps")
    return _jsonable(kwargs), int(float(n_timesteps))


def _jsonable(value: Any) -> Any:
    """Tuples -> lists, recursively (so that kwargs compare equal after a JSON round trip)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value
