"""Saved models of a sweep or of a user (``--model``): which class saved them, loading, their training env.

Saved models of every class load for evaluation (:func:`detect_class`, :func:`load_model`): the model-based
learners, FastSAC and plain SB3 / sb3-contrib zips (older sweeps trained ``sac`` with SB3's class). A user's
model is checked against the environment it is to be evaluated on (:func:`check_model_env`), whose ID can be
read from the files its run wrote next to it (:func:`saved_env_id`).
"""

from __future__ import annotations

import importlib
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_uduc.evaluation.algorithms import FAST_SAC_CLASS_PATH, SB3_SAC_CLASS_PATH, SWM_CLASS_PATH

__all__ = ["ModelEnvMismatchError", "check_model_env", "detect_class", "load_model", "saved_env_id"]


class ModelEnvMismatchError(ValueError):
    """A saved model whose observation/action spaces differ from the environment it is to be evaluated on."""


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
        return SWM_CLASS_PATH if learner is None or learner.name == "sac" else learner.model_based
    if learner is not None and learner.name != "sac":
        return learner.model_free
    return FAST_SAC_CLASS_PATH if "fast_update" in data else SB3_SAC_CLASS_PATH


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
