"""Algorithm registry of the robustness sweep: name -> how to build, train, save and load it.

The paper's baselines (Section 4.1) are MBPO with four ways of training its ensemble -- ``nll`` (plain
MBPO), ``l2``, ``fdiv`` and ``uduc`` -- all built as :class:`sb3_uduc.sac_with_model.SACWithModel` with the
matching ``model_loss``. Two model-free references are built as :class:`sb3_uduc.fast_sac.FastSAC`
(Stable-Baselines3's SAC update, computed faster, plus the entry's ``ent_coef_lr``):

* ``sac`` ("SAC"): **1 gradient step per env step** -- what a user would pick instead of a model-based learner.
  On ``UDUC/WalkerStand-v0@cpu`` (20k steps) it did no worse than SAC at the entry's 10 updates per step
  (median return 407 vs 367 over 2 seeds) and costs about 7x less (about 4 vs 30 min on one core);
* ``sac-utd`` ("SAC (matched UTD)"): the entry's ``gradient_steps``, i.e. the model-based learners' update
  rate, to tell the gain of the model apart from the gain of the extra updates.

Domain randomization (DR, :mod:`sb3_uduc.evaluation.dr`): ``sac-dr`` ("SAC+DR"), ``nll-dr`` ("MBPO+DR") and
``uduc-dr`` ("MBPO+UDUC+DR") are ``sac``, ``nll`` and ``uduc`` -- same class, fixed keyword arguments and zoo
entry -- trained on the randomized task ``make_env(<training env>, randomize=<the sweep's dr_ranges>)``
(:attr:`AlgorithmSpec.randomized`); for the model-based ones the ensemble then sees data from many physics.
Their nominal return, training curve and evaluation cells use the same unrandomized envs as every other
algorithm.

Other learners (:mod:`sb3_uduc.learners`): ``<learner>-nll``, ``<learner>-l2``, ``<learner>-fdiv`` and
``<learner>-uduc`` for ``td3`` (SB3), ``tqc`` and ``crossq`` (sb3-contrib, the ``[contrib]`` extra) are MBPO on
that learner (``TD3WithModel``, ... with the matching ``model_loss``; labels ``MBPO-TD3``, ``MBPO-TD3+UDUC``,
...), and ``td3``, ``tqc``, ``crossq`` its model-free algorithm at 1 gradient step per env step, like ``sac``
(SB3's / sb3-contrib's own class; TD3's ``exploration_noise`` becomes its ``action_noise``). ``sac-nll``,
``sac-l2``, ``sac-fdiv`` and ``sac-uduc`` are other names of ``nll``, ``l2``, ``fdiv`` and ``uduc``. Each
learner reads its own zoo config (``zoo_configs/<learner>_with_model.yml``).

Hyperparameters come from the zoo configs (:func:`sb3_uduc.config.load_zoo_config`); the model-free references
get the same entry with the model-specific keys removed (only the keyword arguments of
:meth:`sb3_uduc.fast_sac.FastSAC.valid_kwargs`, or of the learner's model-free class, are kept), so that all
share the actor/critic settings. Saved models of every class load for evaluation (:func:`detect_class`,
:func:`load_model`): the model-based learners, FastSAC and plain SB3 / sb3-contrib zips (older sweeps
trained ``sac`` with SB3's class).
"""

from __future__ import annotations

import importlib
import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_ALIASES",
    "FALLBACK_SAC_KWARGS",
    "RANDOMIZED_ALGORITHMS",
    "SWEEP_OWNED_KWARGS",
    "AlgorithmSpec",
    "ModelEnvMismatchError",
    "UnknownAlgorithmError",
    "check_model_env",
    "check_overrides",
    "detect_class",
    "get_algorithm",
    "load_model",
    "override_keys",
    "resolve_hyperparams",
    "saved_env_id",
    "validate_algorithms",
    "zoo_entry",
]


class ModelEnvMismatchError(ValueError):
    """A saved model whose observation/action spaces differ from the environment it is to be evaluated on."""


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
    :param model_based: whether the class is a model-based learner (``SACWithModel``, ...: uses the full zoo
        entry) or a model-free one (keeps only the keyword arguments of :meth:`kwarg_names`)
    :param description: one line for ``--list`` and the docs
    :param randomized: trained on the domain-randomized task (the sweep's ``dr_ranges``) instead of the
        nominal one; evaluated like the others
    :param learner: the learner (:mod:`sb3_uduc.learners`): ``sac``, ``td3``, ``tqc`` or ``crossq``; its zoo
        config is ``zoo_configs/<learner>_with_model.yml``
    """

    name: str
    label: str
    class_path: str
    fixed_kwargs: Mapping[str, Any] = field(default_factory=dict)
    model_based: bool = True
    description: str = ""
    randomized: bool = False
    learner: str = "sac"

    def load_class(self) -> type[BaseAlgorithm]:
        """Import the algorithm class.

        :return: the class named by :attr:`class_path`
        :raises ImportError: for a TQC / CrossQ class without sb3-contrib (the message names the extra)
        """
        from sb3_uduc.learners import contrib_missing

        module_name, class_name = self.class_path.split(":")
        try:
            return getattr(importlib.import_module(module_name), class_name)
        except ImportError as exc:
            if "[contrib]" in str(exc) or not (exc.name or "").startswith("sb3_contrib"):
                raise
            raise ImportError(contrib_missing(f"the sweep's {self.name!r}")) from exc

    @property
    def zoo_name(self) -> str:
        """The learner's zoo config name (``sac_with_model``, ``td3_with_model``, ...)."""
        return f"{self.learner}_with_model"

    def kwarg_names(self) -> set[str]:
        """The constructor arguments of the class (``policy`` included).

        :return: names
        """
        if self.model_based:
            return {"policy", *self.load_class().valid_kwargs()}  # type: ignore[attr-defined]
        if self.class_path == _FAST_SAC:
            from sb3_uduc.fast_sac import FastSAC

            return {"policy", *FastSAC.valid_kwargs()}
        from sb3_uduc.learners import get_learner

        return {"policy", *get_learner(self.learner).model_free_kwarg_names()}

    def make(self, policy: Any, env: Any, **kwargs: Any) -> BaseAlgorithm:
        """Build the algorithm (model-free TD3 gets its ``exploration_noise`` as ``action_noise``).

        :param policy: policy name or class
        :param env: the training env
        :param kwargs: constructor keyword arguments
        :return: the algorithm
        """
        if self.model_based or self.class_path == _FAST_SAC:
            return self.load_class()(policy, env, **kwargs)
        from sb3_uduc.learners import make_model_free

        return make_model_free(self.learner, policy, env, **kwargs)


_SWM = "sb3_uduc.sac_with_model:SACWithModel"
_FAST_SAC = "sb3_uduc.fast_sac:FastSAC"
_SB3_SAC = "stable_baselines3:SAC"


def _other_learners() -> dict[str, AlgorithmSpec]:
    """MBPO with each loss on TD3, TQC and CrossQ, and their model-free references (see the module docstring)."""
    from sb3_uduc.learners import LEARNERS

    out: dict[str, AlgorithmSpec] = {}
    suffix = {"nll": "", "l2": "+L2", "fdiv": "+FDIV", "uduc": "+UDUC"}
    for learner in LEARNERS.values():
        if learner.name == "sac":
            continue
        for loss, tail in suffix.items():
            name = f"{learner.name}-{loss}"
            out[name] = AlgorithmSpec(
                name,
                f"MBPO-{learner.label}{tail}",
                learner.model_based,
                {"model_loss": loss},
                description=f"MBPO on {learner.label} ({loss} ensemble loss)",
                learner=learner.name,
            )
        out[learner.name] = AlgorithmSpec(
            learner.name,
            learner.label,
            learner.model_free,
            {"gradient_steps": 1},
            model_based=False,
            description=f"model-free reference: {learner.label} at 1 gradient step per env step",
            learner=learner.name,
        )
    return out


#: The algorithms of the sweep, keyed by command-line name.
ALGORITHMS: dict[str, AlgorithmSpec] = {
    "nll": AlgorithmSpec("nll", "MBPO", _SWM, {"model_loss": "nll"}, description="MBPO (NLL ensemble loss)"),
    "l2": AlgorithmSpec("l2", "MBPO+L2", _SWM, {"model_loss": "l2"}, description="MBPO + L2 regularizer"),
    "fdiv": AlgorithmSpec(
        "fdiv", "MBPO+FDIV", _SWM, {"model_loss": "fdiv"}, description="MBPO + f-divergence regularizer"
    ),
    "uduc": AlgorithmSpec("uduc", "MBPO+UDUC", _SWM, {"model_loss": "uduc"}, description="MBPO + UDUC loss"),
    "sac": AlgorithmSpec(
        "sac",
        "SAC",
        _FAST_SAC,
        {"gradient_steps": 1},
        model_based=False,
        description="model-free reference: FastSAC at 1 gradient step per env step",
    ),
    "sac-utd": AlgorithmSpec(
        "sac-utd",
        "SAC (matched UTD)",
        _FAST_SAC,
        {},
        model_based=False,
        description="FastSAC at the zoo entry's gradient_steps (the model-based learners' update rate)",
    ),
    "nll-dr": AlgorithmSpec(
        "nll-dr",
        "MBPO+DR",
        _SWM,
        {"model_loss": "nll"},
        description="nll trained with domain randomization (the sweep's dr_ranges)",
        randomized=True,
    ),
    "uduc-dr": AlgorithmSpec(
        "uduc-dr",
        "MBPO+UDUC+DR",
        _SWM,
        {"model_loss": "uduc"},
        description="uduc trained with domain randomization (the sweep's dr_ranges)",
        randomized=True,
    ),
    "sac-dr": AlgorithmSpec(
        "sac-dr",
        "SAC+DR",
        _FAST_SAC,
        {"gradient_steps": 1},
        model_based=False,
        description="sac (FastSAC, 1 gradient step per env step) trained with domain randomization",
        randomized=True,
    ),
}

ALGORITHMS.update(_other_learners())

#: Other names of registered algorithms (``sac-uduc`` is ``uduc``: MBPO on SAC).
ALGORITHM_ALIASES: dict[str, str] = {f"sac-{loss}": loss for loss in ("nll", "l2", "fdiv", "uduc")}

#: Algorithms trained on the domain-randomized task (:attr:`AlgorithmSpec.randomized`).
RANDOMIZED_ALGORITHMS: tuple[str, ...] = tuple(name for name, spec in ALGORITHMS.items() if spec.randomized)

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
    key = ALGORITHM_ALIASES.get(key, key)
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
    :param algo: whose zoo config (:attr:`AlgorithmSpec.zoo_name`: ``sac_with_model``, ``td3_with_model``, ...)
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


def detect_class(source: str | Path | bytes) -> str:
    """Which class saved a model zip, read from the saved attributes (SB3 zips do not name the class).

    The model-based learners save ``model_loss`` and their policy class tells the learner (``SACWithModel``,
    ``TD3WithModel``, ...); :class:`~sb3_uduc.fast_sac.FastSAC` saves ``fast_update``; any other SAC zip
    (Stable-Baselines3's own ``SAC``, e.g. the ``sac`` models of older sweeps) is plain SAC, and TD3, TQC or
    CrossQ zips are those classes.

    :param source: path of the ``.zip`` or its bytes
    :return: ``"module:ClassName"``
    :raises ValueError: when ``source`` is not a Stable-Baselines3 model zip
    """
    import json
    import zipfile

    stream: Any = io.BytesIO(source) if isinstance(source, bytes) else source
    try:
        with zipfile.ZipFile(stream) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, OSError) as exc:
        raise ValueError(f"not a Stable-Baselines3 model zip: {exc}") from exc
    from sb3_uduc.learners import learner_of_policy_module

    policy = data.get("policy_class")
    learner = learner_of_policy_module(policy.get("__module__") if isinstance(policy, dict) else None)
    if "model_loss" in data:
        return _SWM if learner is None or learner.name == "sac" else learner.model_based
    if learner is not None and learner.name != "sac":
        return learner.model_free
    return _FAST_SAC if "fast_update" in data else _SB3_SAC


def load_model(class_path: str, source: str | Path | bytes) -> BaseAlgorithm:
    """Load a saved model for evaluation (CPU, no environment attached).

    ``FastSAC.load`` also reads an SB3 ``SAC`` zip (the attributes FastSAC adds take their defaults), so the
    evaluation cells of a sweep whose ``sac`` models were saved by SB3's class still load them.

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


class _RunFileLoader(yaml.SafeLoader):
    """``yaml.safe_load`` plus rl_zoo3's ``args.yml`` tags (OrderedDict, tuple); other Python tags -> None."""


def _ordered_dict(loader: yaml.SafeLoader, node: yaml.Node) -> dict[Any, Any]:
    args = loader.construct_sequence(node, deep=True)  # type: ignore[arg-type]
    return dict(args[0]) if args else {}


_RunFileLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)
_RunFileLoader.add_constructor(
    "tag:yaml.org,2002:python/tuple",
    lambda loader, node: tuple(loader.construct_sequence(node, deep=True)),  # type: ignore[arg-type]
)
_RunFileLoader.add_multi_constructor("tag:yaml.org,2002:python/", lambda loader, suffix, node: None)


def _read_run_file(path: Path) -> Any:
    try:
        text = path.read_text()
        return json.loads(text) if path.suffix == ".json" else yaml.load(text, Loader=_RunFileLoader)
    except (OSError, ValueError, yaml.YAMLError):
        return None


def saved_env_id(model_path: str | Path) -> tuple[str, Path] | None:
    """The environment a saved model was trained on, read from the files its run wrote next to it.

    Looked up, in order: ``config.yml`` / ``results.json`` in the same folder (``python -m sb3_uduc train``),
    ``<folder>/<zip name>/args.yml`` (rl_zoo3 / ``python -m sb3_uduc.zoo``), and ``../sweep.json`` for a
    sweep's ``models/<algo>-seed<N>.zip``.

    :param model_path: path of the ``.zip``
    :return: ``(env ID, the file that names it)``, or ``None`` when no such file names one
    """
    path = Path(model_path)
    folder = path.parent
    candidates: list[tuple[Path, Sequence[str]]] = [
        (folder / "config.yml", ("env",)),
        (folder / "results.json", ("env",)),
        (folder / path.stem / "args.yml", ("env",)),
    ]
    if folder.name == "models":
        candidates.append((folder.parent / "sweep.json", ("fingerprint", "env_id")))
    for file, keys in candidates:
        if not file.is_file():
            continue
        value: Any = _read_run_file(file)
        for key in keys:
            value = value.get(key) if isinstance(value, Mapping) else None
        if isinstance(value, str) and value:
            return value, file
    return None


def check_model_env(model_path: str | Path, env_id: str) -> None:
    """Check that a saved model's observation and action spaces are those of ``env_id`` (once, up front).

    :param model_path: path of the ``.zip``
    :param env_id: the environment it is to be evaluated on (its perturbed variants have the same spaces)
    :raises ModelEnvMismatchError: when a space differs; the message shows both and says what to pass
    :raises ValueError: when the file is not a Stable-Baselines3 model zip
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    from sb3_uduc.envs import make_env

    try:
        data, _, _ = load_from_zip_file(model_path, device="cpu", load_data=True, print_system_info=False)
    except Exception as exc:  # zipfile / pickle / json errors of a file that is not a model
        raise ValueError(f"--model {model_path}: not a Stable-Baselines3 model zip ({exc})") from exc
    obs_space, act_space = (data or {}).get("observation_space"), (data or {}).get("action_space")
    env = make_env(env_id)
    try:
        mismatch = [
            f"{what} space: model {mine}, env {theirs}"
            for what, mine, theirs in (
                ("observation", obs_space, env.observation_space),
                ("action", act_space, env.action_space),
            )
            if mine is not None and mine != theirs
        ]
    finally:
        env.close()
    if mismatch:
        raise ModelEnvMismatchError(
            f"--model {model_path} was not trained on {env_id}: {'; '.join(mismatch)}. "
            "Pass the --env it was trained on"
        )
