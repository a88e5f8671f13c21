"""Training cells taken from the finished runs of another study instead of training them again.

A policy trained with the same class, settings, env, seed and number of env steps is the same policy: how a
run is evaluated on the way (its curve's episodes and seeds) does not touch the training's random state
(``tests/test_imported_runs.py`` trains both ways and compares the weights). So the robustness sweep
(``--import-runs``) and the coefficient tuner's RL confirmation (``tune-reg --import-runs``) reuse the runs of
the sample-efficiency benchmark (``benchmarks/sample_efficiency.py``, which keeps each run's final model and
settings) and the sweep reuses the tuner's RL cells (``rl/rl_cells.jsonl``) where their fingerprint matches;
each evaluates the copied model with its own protocol.

A run matches a planned training cell when its env, seed and env steps are the cell's, its class is the
cell's class and its constructor settings have the cell's :func:`settings_fingerprint`.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import shutil
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["find_run", "import_train_cell", "read_runs", "settings_fingerprint"]


def settings_fingerprint(kwargs: Mapping[str, Any]) -> str:
    """The constructor settings in a canonical JSON form (what must be equal for two trainings to be one).

    Two spellings of one setting are made one: a model-based learner's model options that are not given take
    their defaults (:class:`~sb3_uduc.hyperparams.model_options.ModelOptions`), a ``reg_coef`` mapping becomes
    the coefficient of the learner's ``model_loss`` (the one it trains with); and SB3 writes ``use_sde`` into
    ``policy_kwargs`` when it builds a SAC (in place, so a run that recorded its settings after building has
    it): it is filled in from the settings' own ``use_sde`` on both sides.

    :param kwargs: constructor keyword arguments (``policy`` included)
    :return: a JSON string with sorted keys
    """
    from dataclasses import MISSING, fields

    from sb3_uduc.hyperparams.model_options import ModelOptions

    data = json.loads(json.dumps(dict(kwargs), default=repr))
    if "model_loss" in data:
        for f in fields(ModelOptions):
            if f.name not in data and f.default is not MISSING:
                data[f.name] = json.loads(json.dumps(f.default))
        if isinstance(data.get("reg_coef"), dict):
            data["reg_coef"] = data["reg_coef"].get(data["model_loss"])
        if isinstance(data.get("reg_coef"), int):
            data["reg_coef"] = float(data["reg_coef"])
    policy_kwargs = data.get("policy_kwargs")
    if isinstance(policy_kwargs, dict):
        policy_kwargs.setdefault("use_sde", bool(data.get("use_sde", False)))
    return json.dumps(data, sort_keys=True)


def _resolve(class_path: str) -> Any:
    module, _, name = class_path.partition(":")
    obj: Any = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def _benchmark_curve(row: Mapping[str, Any]) -> dict[str, Any] | None:
    if not (isinstance(row.get("timesteps"), list) and row.get("returns")):
        return None
    return {
        "freq": int(row["timesteps"][0]),
        "episodes": len(row["returns"][0]),
        "seed": None,
        "seed_base": 10_000,  # benchmarks/sample_efficiency.py: episode i reset with seed 10_000 + i
        "timesteps": [int(x) for x in row["timesteps"]],
        "rewards": [[float(x) for x in r] for r in row["returns"]],
        "eval_s": float(row.get("eval_s", 0.0)),
    }


def read_runs(paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """The finished runs with a saved model in the given files, in one form.

    Two kinds of file: the sample-efficiency benchmark's ``runs.jsonl`` (``benchmarks/sample_efficiency.py``)
    and the coefficient tuner's ``rl_cells.jsonl`` (``tune-reg``: training rows as the sweep writes them).

    :param paths: JSONL files (or folders holding a ``runs.jsonl`` or ``rl_cells.jsonl``)
    :return: the runs: ``env``, ``seed``, ``steps``, ``kwargs``, ``class_path``, ``model_file`` (absolute path of
        its zip), ``model_sha256``, ``code``, ``cpu``, ``finished``, ``wall_s``, ``curve`` (a ``train_curve`` or
        ``None``) and ``runs_file``
    :raises FileNotFoundError: a path that does not exist
    """
    runs: list[dict[str, Any]] = []
    for given in paths:
        path = Path(given)
        if path.is_dir():
            path = next(
                (path / n for n in ("runs.jsonl", "rl_cells.jsonl") if (path / n).exists()),
                path / "runs.jsonl",
            )
        if not path.exists():
            raise FileNotFoundError(
                f"no runs file at {path} (expected a sample-efficiency runs.jsonl or a tune-reg rl_cells.jsonl)"
            )
        for line in path.read_text(encoding="utf-8").splitlines():
            if not line.strip():
                continue
            row = json.loads(line)
            if not row.get("model") or "kwargs" not in row or "class_path" not in row:
                continue  # a run from before the benchmark kept its model
            model_file = (path.parent / row["model"]).resolve()
            if not model_file.exists():
                continue
            tuner = row.get("kind") == "train"
            runs.append(
                {
                    "learner": row.get("algo") if tuner else row.get("learner"),
                    "env": row["env_id"] if tuner else row.get("env"),
                    "seed": int(row["seed"]),
                    "steps": int(row["timesteps"] if tuner else row.get("steps", -1)),
                    "kwargs": row["kwargs"],
                    "class_path": row["class_path"],
                    "model_file": str(model_file),
                    "model_sha256": row.get("model_sha256"),
                    "code": row.get("code"),
                    "cpu": row.get("cpu"),
                    "finished": row.get("finished"),
                    "wall_s": float(row.get("wall_s", 0.0)),
                    "versions": row.get("versions"),
                    "curve": row.get("train_curve") if tuner else _benchmark_curve(row),
                    "runs_file": str(path.resolve()),
                }
            )
    return runs


def find_run(runs: Sequence[Mapping[str, Any]], payload: Mapping[str, Any]) -> dict[str, Any] | None:
    """The run that trained exactly what a training cell would train, if any.

    :param runs: :func:`read_runs`
    :param payload: a training cell's payload (``class_path``, ``kwargs``, ``env_id``, ``seed``, ``timesteps``)
    :return: the matching run (the last one when several match) or ``None``
    """
    if payload.get("randomize"):
        return None  # the runs train on the nominal task only
    want = settings_fingerprint(payload["kwargs"])
    cls = _resolve(str(payload["class_path"]))
    found = None
    for run in runs:
        if (
            run.get("env") == payload["env_id"]
            and run["seed"] == int(payload["seed"])
            and run["steps"] == int(payload["timesteps"])
            and _resolve(str(run["class_path"])) is cls
            and settings_fingerprint(run["kwargs"]) == want
        ):
            found = dict(run)
    return found


def import_train_cell(payload: Mapping[str, Any], run: Mapping[str, Any]) -> dict[str, Any]:
    """Copy a matching run's model to the cell's ``model_path`` and build the cell's training row.

    The nominal return (when the payload asks for ``nominal_episodes``) is evaluated here with the cell's own
    seeds; the run's curve becomes the row's ``train_curve`` (its episodes start from the run's seeds).

    :param payload: the training cell's payload (as for :func:`~sb3_uduc.evaluation.cells.run_train_cell`)
    :param run: :func:`find_run`'s match
    :return: the training row, with ``imported_from`` naming the run (file, code version, host CPU)
    :raises ValueError: the run's model file is not the one it recorded (its SHA-256 differs)
    """
    from sb3_uduc.evaluation.cells import init_worker, nominal_record, package_versions, train_row_identity
    from sb3_uduc.evaluation.saved_models import load_model

    init_worker()
    data = Path(run["model_file"]).read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    if run.get("model_sha256") and sha != run["model_sha256"]:
        raise ValueError(
            f"{run['model_file']}: SHA-256 {sha[:12]} is not the run's recorded {run['model_sha256'][:12]}"
        )
    target = Path(payload["model_path"])
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    shutil.copyfile(run["model_file"], tmp)
    tmp.replace(target)
    nominal: dict[str, Any] = {}
    nominal_s = 0.0
    if int(payload.get("nominal_episodes", 0)) > 0:
        nominal, nominal_s = nominal_record(load_model(str(payload["class_path"]), target), payload)
    row: dict[str, Any] = {
        **train_row_identity(payload),
        "model_sha256": sha,
        **nominal,
        "wall_s": float(run.get("wall_s", 0.0)),  # the training's
        "eval_s": round(nominal_s, 3),
        "versions": run.get("versions") or package_versions(),  # the training's where it recorded them
        "code": run.get("code"),  # the training's, as in a trained cell's row
        "cpu": run.get("cpu"),
        "imported_from": {
            "runs_file": run["runs_file"],
            "learner": run.get("learner"),
            "code": run.get("code"),
            "cpu": run.get("cpu"),
            "finished": run.get("finished"),
        },
    }
    if run.get("curve"):
        row["train_curve"] = run["curve"]
    return row
