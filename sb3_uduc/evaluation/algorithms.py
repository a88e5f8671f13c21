"""Algorithm registry of the robustness sweep: name -> how to build, train, save and load it.

The paper's baselines (Section 4.1) are MBPO with four ways of training its ensemble -- ``nll`` (plain
MBPO), ``l2``, ``fdiv`` and ``uduc`` -- all built as :class:`sb3_uduc.sac_with_model.SACWithModel` with the
matching ``model_loss``; ``sac`` is plain Stable-Baselines3 SAC, the model-free reference.

Hyperparameters come from the zoo configs (:func:`sb3_uduc.config.load_zoo_config`); plain SAC gets the same
entry with the model-specific keys removed (only the keyword arguments that :class:`stable_baselines3.SAC`
accepts are kept), so that both share the actor/critic settings.
"""

from __future__ import annotations

import importlib
import inspect
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = [
    "ALGORITHMS",
    "FALLBACK_SAC_KWARGS",
    "AlgorithmSpec",
    "UnknownAlgorithmError",
    "detect_class",
    "get_algorithm",
    "load_model",
    "resolve_hyperparams",
    "validate_algorithms",
    "zoo_entry",
]


class UnknownAlgorithmError(KeyError):
    """An algorithm name that is not in :data:`ALGORITHMS` (the message lists the valid ones)."""

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class AlgorithmSpec:
    """One entry of the algorithm registry.

    :param name: registry key used on the command line (``nll``, ``uduc``, ``sac``, ...)
    :param label: legend label in tables and plots (the paper's names: ``MBPO``, ``MBPO+UDUC``, ...)
    :param class_path: ``"module:ClassName"`` of the SB3 algorithm class
    :param fixed_kwargs: constructor keyword arguments that define the variant (e.g. ``model_loss="uduc"``);
        they override the zoo config
    :param model_based: whether the class is ``SACWithModel`` (uses the full zoo entry) or plain SAC
        (keeps only the keyword arguments SAC accepts)
    """

    name: str
    label: str
    class_path: str
    fixed_kwargs: Mapping[str, Any] = field(default_factory=dict)
    model_based: bool = True

    def load_class(self) -> type[BaseAlgorithm]:
        """Import the algorithm class.

        :return: the class named by :attr:`class_path`
        """
        module_name, class_name = self.class_path.split(":")
        return getattr(importlib.import_module(module_name), class_name)


_SWM = "sb3_uduc.sac_with_model:SACWithModel"

#: The algorithms of the sweep, keyed by command-line name.
ALGORITHMS: dict[str, AlgorithmSpec] = {
    "nll": AlgorithmSpec("nll", "MBPO", _SWM, {"model_loss": "nll"}),
    "l2": AlgorithmSpec("l2", "MBPO+L2", _SWM, {"model_loss": "l2"}),
    "fdiv": AlgorithmSpec("fdiv", "MBPO+FDIV", _SWM, {"model_loss": "fdiv"}),
    "uduc": AlgorithmSpec("uduc", "MBPO+UDUC", _SWM, {"model_loss": "uduc"}),
    "sac": AlgorithmSpec("sac", "SAC", "stable_baselines3:SAC", {}, model_based=False),
}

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


def get_algorithm(name: str) -> AlgorithmSpec:
    """Look an algorithm up in the registry.

    :param name: registry key (case-insensitive)
    :return: its :class:`AlgorithmSpec`
    :raises UnknownAlgorithmError: for a name that is not registered; the message lists the valid names
    """
    key = name.lower()
    if key not in ALGORITHMS:
        raise UnknownAlgorithmError(f"unknown algorithm {name!r}; valid algorithms: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[key]


def validate_algorithms(names: Sequence[str]) -> list[str]:
    """Normalize and check a list of algorithm names (duplicates removed, order kept).

    :param names: algorithm names
    :return: the lower-cased names
    :raises UnknownAlgorithmError: for any unknown name
    """
    out: list[str] = []
    for name in names:
        key = get_algorithm(name).name
        if key not in out:
            out.append(key)
    if not out:
        raise UnknownAlgorithmError(f"no algorithm given; valid algorithms: {', '.join(ALGORITHMS)}")
    return out


def _sac_init_params() -> set[str]:
    from stable_baselines3 import SAC

    return set(inspect.signature(SAC.__init__).parameters) - {"self", "env"}


def zoo_entry(env_id: str, variant: str | None) -> dict[str, Any] | None:
    """The zoo entry for an environment (a fresh dict), or ``None`` when there is none.

    :param env_id: environment ID (perturbed suite IDs use their nominal entry)
    :param variant: zoo variant; ``None`` = the un-suffixed (paper) entry
    :return: the entry, or ``None`` when the file has no entry for ``env_id`` and ``variant`` is ``None``
    :raises ValueError: when a named ``variant`` does not exist
    """
    try:
        from sb3_uduc.config import load_zoo_config
    except ImportError:
        return None
    try:
        return dict(load_zoo_config(env_id, conf=None, variant=variant))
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
    :param overrides: keyword arguments applied last (``--hyperparams``)
    :param timesteps: training steps; ``None`` = the zoo entry's ``n_timesteps``
    :return: ``(kwargs, n_timesteps)``; ``kwargs`` includes ``policy`` and is JSON-serializable
    :raises ValueError: when no training length is known or an override is not accepted
    """
    spec = get_algorithm(algo)
    zoo = zoo_entry(env_id, variant)
    if zoo is None:
        if spec.model_based:
            raise ValueError(
                f"no zoo config for {env_id!r}; {spec.name!r} (SACWithModel) needs one "
                "(plain 'sac' falls back to small built-in settings)"
            )
        zoo = dict(FALLBACK_SAC_KWARGS)
    n_timesteps = zoo.pop("n_timesteps", None)
    for key in _ZOO_ONLY_KEYS:
        zoo.pop(key, None)
    kwargs: dict[str, Any] = {"policy": "MlpPolicy", **zoo, **dict(spec.fixed_kwargs)}
    if not spec.model_based:
        allowed = _sac_init_params()
        kwargs = {k: v for k, v in kwargs.items() if k in allowed}
    for key, value in (overrides or {}).items():
        if not spec.model_based and key not in _sac_init_params():
            continue  # model-specific override: meaningless for plain SAC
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


def detect_class(source: str | Path | bytes) -> str:
    """Which class saved a model zip: ``SACWithModel`` (its data has ``model_loss``) or plain ``SAC``.

    :param source: path of the ``.zip`` or its bytes
    :return: ``"module:ClassName"``
    """
    import json
    import zipfile

    stream: Any = io.BytesIO(source) if isinstance(source, bytes) else source
    try:
        with zipfile.ZipFile(stream) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, OSError) as exc:
        raise ValueError(f"not a Stable-Baselines3 model zip: {exc}") from exc
    return _SWM if "model_loss" in data else "stable_baselines3:SAC"


def load_model(class_path: str, source: str | Path | bytes) -> BaseAlgorithm:
    """Load a saved model for evaluation (CPU, no environment attached).

    :param class_path: ``"module:ClassName"``, or ``"auto"`` (:func:`detect_class`)
    :param source: path of the ``.zip`` or its bytes
    :return: the loaded model
    """
    if class_path == "auto":
        class_path = detect_class(source)
    module_name, class_name = class_path.split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    stream: Any = io.BytesIO(source) if isinstance(source, bytes) else source
    return cls.load(stream, device="cpu")
