"""Zoo configs: hyperparameters of the model-based learners in rl_zoo3's YAML format, one file per learner.

``zoo_configs/sac_with_model.yml`` (:class:`~sb3_uduc.SACWithModel`, the default), ``td3_with_model.yml``,
``tqc_with_model.yml`` and ``crossq_with_model.yml``: the file of a learner is ``<algo>.yml`` where ``algo`` is
its model-based name (the ``algo`` argument of the functions below, :func:`default_conf`). The bundled files
ship inside the package (``sb3_uduc/zoo_configs/``, listed in ``package_data``); the repository's top-level
``zoo_configs/*.yml`` are symlinks to them, so the CLI example ``--conf zoo_configs/sac_with_model.yml`` works
from a checkout and rl_zoo3 reads the same files.

Entries are keyed by env ID; a variant is a suffix ``@<variant>`` on the key (``UDUC/WalkerStand-v0@cpu``).
No suffix is the paper's settings (variant ``"paper"``). Perturbed suite IDs use their nominal task's entry.

>>> cfg = load_zoo_config("UDUC/WalkerStand-v0", variant="cpu")
>>> cfg["n_timesteps"], cfg["policy_kwargs"]
(20000, {'net_arch': [256, 256]})
"""

from __future__ import annotations

import copy
import difflib
from pathlib import Path
from typing import Any

import yaml

from sb3_uduc.hyperparams.policy_kwargs import ZooConfigError, parse_policy_kwargs
from sb3_uduc.hyperparams.problems import HyperparameterError
from sb3_uduc.hyperparams.schema import validate_hyperparams

__all__ = [
    "DEFAULT_CONF",
    "PAPER_VARIANT",
    "VARIANT_SEP",
    "ZooConfigError",
    "ZooEntryNotFoundError",
    "ZooHyperparameterError",
    "config_key",
    "default_conf",
    "describe_unknown",
    "list_zoo_entries",
    "load_zoo_config",
    "parse_policy_kwargs",
    "raw_zoo_entry",
    "read_zoo_file",
    "valid_config_keys",
]

#: Folder of the bundled config files (inside the package, so they are found after a regular install too).
ZOO_CONFIG_DIR: Path = Path(__file__).resolve().parent / "zoo_configs"

#: The model-based learner whose file the functions below read by default.
DEFAULT_ALGO = "sac_with_model"

#: The bundled config file of SACWithModel.
DEFAULT_CONF: Path = ZOO_CONFIG_DIR / f"{DEFAULT_ALGO}.yml"

#: Separator between env ID and variant in a top-level key (``UDUC/WalkerStand-v0@cpu``).
VARIANT_SEP = "@"

#: Name of the entry without a suffix (the paper's settings).
PAPER_VARIANT = "paper"

#: rl_zoo3 keys that are not constructor arguments (``n_timesteps`` is returned as the training length).
ZOO_META_KEYS: tuple[str, ...] = ("n_timesteps", "policy")


class ZooEntryNotFoundError(KeyError):
    """No entry for an env ID / variant (the message lists the available entries)."""

    def __str__(self) -> str:  # KeyError prints the repr of its message otherwise
        return str(self.args[0]) if self.args else ""


def default_conf(algo: str = DEFAULT_ALGO) -> Path:
    """The bundled config file of a model-based learner.

    :param algo: ``sac_with_model``, ``td3_with_model``, ``tqc_with_model`` or ``crossq_with_model``
    :return: ``sb3_uduc/zoo_configs/<algo>.yml``
    :raises ValueError: for another name (the message lists the valid ones)
    """
    from sb3_uduc.registry import learner_of_zoo_name

    learner_of_zoo_name(algo)  # validates
    return ZOO_CONFIG_DIR / f"{algo}.yml"


def valid_config_keys(algo: str = DEFAULT_ALGO) -> list[str]:
    """Keys an entry may have: ``n_timesteps``, ``policy`` and every keyword argument of the learner.

    :param algo: the model-based learner (``sac_with_model``, ``td3_with_model``, ...)
    :return: sorted key names
    :raises ImportError: for ``tqc_with_model`` / ``crossq_with_model`` without sb3-contrib
    """
    from sb3_uduc.registry import learner_of_zoo_name

    cls = learner_of_zoo_name(algo).model_based_class()
    return sorted({*ZOO_META_KEYS, *cls.valid_kwargs()})


def read_zoo_file(conf: str | Path | None = None, algo: str = DEFAULT_ALGO) -> dict[str, dict[str, Any]]:
    """Read a whole zoo config file (YAML, ``yaml.safe_load`` like rl_zoo3).

    :param conf: path of the YAML file (default: the learner's bundled one, :func:`default_conf`)
    :param algo: the model-based learner whose bundled file is the default
    :return: ``{top-level key: raw entry}``
    :raises FileNotFoundError: when the file does not exist
    :raises ZooConfigError: for invalid YAML or a file that is not a mapping of mappings
    """
    path = Path(default_conf(algo) if conf is None else conf)
    if not path.is_file():
        raise FileNotFoundError(f"zoo config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ZooConfigError(f"invalid YAML in {path}: {exc}") from exc
    if not isinstance(data, dict):
        raise ZooConfigError(
            f"{path}: expected a mapping of env IDs to hyperparameter mappings, got {type(data).__name__}"
        )
    for key, entry in data.items():
        if not isinstance(entry, dict):
            raise ZooConfigError(
                f"{path}: entry {key!r} must be a mapping of hyperparameters, got {type(entry).__name__}"
            )
    return data


def list_zoo_entries(conf: str | Path | None = None, algo: str = DEFAULT_ALGO) -> list[str]:
    """Top-level keys of a zoo config file.

    :param conf: path of the YAML file (default: the learner's bundled one)
    :param algo: the model-based learner whose bundled file is the default
    :return: keys in file order (``"UDUC/WalkerStand-v0"``, ``"UDUC/WalkerStand-v0@cpu"``, ...)
    """
    return list(read_zoo_file(conf, algo))


def _nominal_id(env_id: str) -> str:
    """Suite IDs -> their nominal base ID (perturbed tasks share the nominal task's config)."""
    try:
        from sb3_uduc.envs import is_uduc_id, parse_env_id
    except ImportError:  # pragma: no cover - the envs package is part of the project
        return env_id
    if is_uduc_id(env_id):
        spec, _ = parse_env_id(env_id)
        return spec.base_id
    return env_id


def config_key(env_id: str, variant: str | None = None) -> str:
    """Top-level key of an env ID and variant.

    :param env_id: any gymnasium ID; suite IDs (also perturbed ones) map to their nominal base ID
    :param variant: ``None`` or ``"paper"`` for the un-suffixed entry, else the ``@<variant>`` suffix
    :return: e.g. ``"UDUC/WalkerStand-v0@cpu"``
    """
    base = _nominal_id(env_id)
    if variant is None or variant == PAPER_VARIANT:
        return base
    return f"{base}{VARIANT_SEP}{variant}"


def _variants_of(keys: list[str], base: str) -> list[str]:
    out = []
    for key in keys:
        name, _, variant = key.partition(VARIANT_SEP)
        if name == base:
            out.append(variant or PAPER_VARIANT)
    return out


def raw_zoo_entry(
    env_id: str, conf: str | Path | None = None, variant: str | None = None, algo: str = DEFAULT_ALGO
) -> dict[str, Any]:
    """One entry as written in the file (merge keys resolved, nothing else converted): what rl_zoo3 reads.

    :param env_id: env ID (perturbed suite IDs use their nominal task's entry)
    :param conf: path of the YAML file (default: the learner's bundled one)
    :param variant: ``None``/``"paper"`` or a suffix such as ``"cpu"``
    :param algo: the model-based learner whose bundled file is the default
    :return: a deep copy of the entry
    :raises ZooEntryNotFoundError: when the file has no such entry (lists what it has)
    """
    data = read_zoo_file(conf, algo)
    key = config_key(env_id, variant)
    if key not in data:
        base = _nominal_id(env_id)
        variants = _variants_of(list(data), base)
        where = conf if conf is not None else default_conf(algo)
        if variants:
            msg = f"no zoo config variant {variant or PAPER_VARIANT!r} for {base!r} in {where}; valid variants: {', '.join(variants)}"
        else:
            close = difflib.get_close_matches(key, list(data), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            msg = f"no zoo config entry {key!r} in {where}{hint}; valid entries: {', '.join(data)}"
        raise ZooEntryNotFoundError(msg)
    return copy.deepcopy(data[key])


def describe_unknown(unknown: list[str], valid: list[str] | tuple[str, ...]) -> str:
    """``'lr' (did you mean 'model_lr'?), 'foo'``: unknown names, each with its closest valid name if any.

    :param unknown: the unknown names
    :param valid: the valid names
    :return: the comma-separated description
    """
    hints = []
    for key in unknown:
        close = difflib.get_close_matches(key, list(valid), n=1)
        hints.append(f"{key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    return ", ".join(hints)


class ZooHyperparameterError(ZooConfigError, HyperparameterError):
    """A zoo entry with an invalid value: both a :class:`ZooConfigError` and a
    :class:`~sb3_uduc.hyperparams.HyperparameterError` (the message names the key, the value, what is expected
    and the entry)."""


def _convert(entry: dict[str, Any], where: str, algo: str = DEFAULT_ALGO) -> dict[str, Any]:
    """Check an entry's keys and values and convert them (see :func:`load_zoo_config`)."""
    valid = valid_config_keys(algo)
    unknown = sorted(set(entry) - set(valid))
    if unknown:
        raise ZooConfigError(
            f"{where}: unknown key(s) {describe_unknown(unknown, valid)}; valid keys: {', '.join(valid)}"
        )
    try:
        # numeric strings (YAML 1.1 reads 1e-3 as a string), n_timesteps 2e5 -> int, train_freq lists ->
        # tuples (as rl_zoo3 does), policy_kwargs strings evaluated
        return validate_hyperparams(entry, where=where)
    except HyperparameterError as exc:
        raise ZooHyperparameterError(exc.problems, exc.where) from None


def load_zoo_config(
    env_id: str, conf: str | Path | None = None, variant: str | None = None, algo: str = DEFAULT_ALGO
) -> dict[str, Any]:
    """A learner's keyword arguments (plus ``n_timesteps`` and ``policy``) for an env from a zoo config.

    Every value is checked by key (:func:`sb3_uduc.hyperparams.validate_hyperparams`) and converted:
    ``policy_kwargs`` strings are evaluated, numeric strings become numbers (YAML 1.1 reads ``1e-3`` as a
    string), ``n_timesteps`` becomes an int and ``train_freq`` lists become tuples (as rl_zoo3 does). The result
    can be passed straight on: ``SACWithModel(env_id, **cfg)`` (``TD3WithModel`` for ``algo="td3_with_model"``).

    :param env_id: env ID; perturbed suite IDs (``UDUC/WalkerWalk-damping5-v0``) use the nominal entry
    :param conf: path of the YAML file (default: the learner's bundled ``zoo_configs/<algo>.yml``)
    :param variant: ``None``/``"paper"`` = the paper's settings (the un-suffixed key), ``"cpu"`` = the
        CPU-sized entry, or any other ``@<variant>`` suffix present in the file
    :param algo: the model-based learner (``sac_with_model``, ``td3_with_model``, ``tqc_with_model``,
        ``crossq_with_model``): its bundled file is the default and its keyword arguments are the valid keys
    :return: a fresh dict
    :raises FileNotFoundError: when ``conf`` does not exist
    :raises ZooEntryNotFoundError: (a ``KeyError``) when there is no entry for the env/variant
    :raises ZooConfigError: (a ``ValueError``) for invalid YAML or unknown keys (the message lists valid ones);
        :class:`ZooHyperparameterError` (also a :class:`~sb3_uduc.hyperparams.HyperparameterError`) for an
        invalid value (the message names the key, the value and what is expected)
    """
    entry = raw_zoo_entry(env_id, conf, variant, algo)
    where = f"zoo entry {config_key(env_id, variant)} in {conf if conf is not None else default_conf(algo)}"
    return _convert(entry, where, algo)
