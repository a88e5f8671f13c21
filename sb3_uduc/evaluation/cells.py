"""The two kinds of sweep cells and the functions that run them (in any worker process).

* A **training cell** ``(algo, seed)`` trains one model on the nominal task and saves it. Its row also
  records the model's **nominal return** (``nominal_rewards``: ``nominal_episodes`` deterministic episodes on
  the training env, after training) and, with ``train_eval_freq > 0``, a **training curve**
  (``train_curve``: every ``train_eval_freq`` env steps, ``train_eval_episodes`` deterministic episodes on a
  separate copy of the training env). A domain-randomization cell (payload ``randomize``: the ``*-dr``
  algorithms) trains on ``make_env(env_id, randomize=...)``
  (:func:`~sb3_uduc.evaluation.episodes.make_train_env`) and records the ranges in its row (``randomize``);
  its nominal return and training curve are still played on the nominal, unrandomized ``env_id``, like every
  other cell's.
* An **evaluation cell** ``(algo, seed, param, value)`` runs ``n_episodes`` deterministic episodes of that
  model on the perturbed task ID.

The episodes, their envs and seeds are those of :mod:`sb3_uduc.evaluation.episodes`. Cell functions take and
return plain JSON-serializable dicts (the *payload* and the *row*), so the same functions run in-process, in a
``spawn`` process pool or as Ray tasks; the driver alone writes the rows to the results file
(:class:`~sb3_uduc.evaluation.cell_store.CellStore`).
"""

from __future__ import annotations

import copy
import hashlib
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sb3_uduc.allocator import tune_malloc_from_env
from sb3_uduc.evaluation.atomic_files import atomic_write_bytes
from sb3_uduc.evaluation.cell_store import cell_key
from sb3_uduc.evaluation.episodes import (
    TrainingCurveCallback,
    evaluate_episodes,
    make_eval_env,
    make_train_env,
)
from sb3_uduc.evaluation.host import VERSIONED_PACKAGES, code_version, cpu_model, package_versions

__all__ = [
    "VERSIONED_PACKAGES",
    "init_worker",
    "nominal_record",
    "package_versions",
    "run_cell",
    "run_eval_cell",
    "run_train_cell",
    "train_row_identity",
]

_WORKER_READY = False
# Loaded models of this worker process: evaluation cells of the same (algo, seed) reuse them.
_MODEL_CACHE: dict[str, Any] = {}
_MODEL_CACHE_SIZE = 4


def _exit_with_parent(parent_pid: int) -> None:
    """Watchdog thread of a pool worker: end this process when the driver is gone (e.g. ``kill -9``)."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(1)


def init_worker(watch_parent: bool = False) -> None:
    """Prepare a worker process: one torch thread, headless MuJoCo, task IDs registered.

    Idempotent; called as the process-pool initializer and at the start of every cell (for Ray workers).

    :param watch_parent: end this process as soon as its parent dies (local pool workers: a killed driver
        must not leave workers training on)
    """
    global _WORKER_READY
    if _WORKER_READY:
        return
    if watch_parent:
        import threading

        threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)
    tune_malloc_from_env()
    from sb3_uduc.envs import register_envs

    register_envs()  # the UDUC/... IDs (idempotent: importing the package registered them already)

    _WORKER_READY = True


def run_train_cell(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Train one model on the nominal task (or its domain-randomized version) and save it.

    :param payload: ``algo``, ``seed``, ``env_id`` (nominal), ``class_path``, ``kwargs`` (constructor keyword
        arguments incl. ``policy``), ``timesteps``, ``model_path`` (absolute) and ``return_bytes`` (return the
        zip in the row's ``model_bytes`` instead of writing ``model_path``: for Ray workers without the
        results folder); optional ``nominal_episodes`` and ``nominal_seed`` (nominal return after training;
        0 episodes = none), ``train_eval_freq``, ``train_eval_episodes`` and ``train_eval_seed`` (training
        curve; freq 0 = none); optional ``randomize`` (DR ranges: train on the randomized ``env_id``, see
        :func:`~sb3_uduc.evaluation.episodes.make_train_env`; the nominal return and the curve stay on the
        nominal ``env_id``)
    :return: the result row (JSON-serializable except ``model_bytes``); with ``nominal_rewards`` /
        ``nominal_lengths`` / ``nominal_seed`` and ``train_curve`` where asked for, ``randomize`` for a DR
        cell, and ``eval_s`` (seconds of ``wall_s`` spent in those evaluations)
    """
    init_worker()
    from sb3_uduc.evaluation.algorithms import get_algorithm

    start = time.perf_counter()
    spec = get_algorithm(payload["algo"])
    kwargs = copy.deepcopy(dict(payload["kwargs"]))  # SB3 edits policy_kwargs in place
    policy = kwargs.pop("policy", "MlpPolicy")
    if spec.model_based:
        kwargs["zoo_variant"] = None  # the payload holds the complete, already resolved settings
    env_id = str(payload["env_id"])
    randomize = payload.get("randomize") or None
    env = make_train_env(env_id, randomize)
    model = spec.make(policy, env, seed=int(payload["seed"]), verbose=0, device="cpu", **kwargs)
    curve = None
    if int(payload.get("train_eval_freq", 0)) > 0:
        curve = TrainingCurveCallback(
            env_id,
            int(payload["train_eval_freq"]),
            int(payload.get("train_eval_episodes", 5)),
            int(payload.get("train_eval_seed", 0)),
        )
    model.learn(
        total_timesteps=int(payload["timesteps"]),
        callback=None if curve is None else curve.callback(),
        progress_bar=False,
    )
    ep_rewards = [float(r) for r in env.get_episode_rewards()]
    env.close()
    eval_s = 0.0 if curve is None else curve.eval_s
    nominal, nominal_s = nominal_record(model, payload)
    eval_s += nominal_s
    buffer = _save_model_bytes(model)
    row: dict[str, Any] = {
        **train_row_identity(payload),
        "train_episodes": len(ep_rewards),
        "last_train_reward": ep_rewards[-1] if ep_rewards else None,
        "model_sha256": hashlib.sha256(buffer).hexdigest(),
        **({"randomize": randomize} if randomize else {}),
        **nominal,
        "wall_s": round(time.perf_counter() - start, 3),
        "eval_s": round(eval_s, 3),
        "versions": package_versions(),
        "code": code_version(),
        "cpu": cpu_model(),
    }
    if curve is not None:
        row["train_curve"] = curve.record()
    if payload.get("return_bytes"):
        row["model_bytes"] = buffer
    else:
        atomic_write_bytes(Path(payload["model_path"]), buffer)
    return row


def train_row_identity(payload: Mapping[str, Any]) -> dict[str, Any]:
    """The fields of a training row that say which cell it is (from its payload).

    :param payload: the training cell's payload
    :return: ``kind``, ``algo``, ``seed``, ``env_id``, ``class_path``, ``kwargs``, ``timesteps``, ``model``
    """
    return {
        "kind": "train",
        "algo": payload["algo"],
        "seed": int(payload["seed"]),
        "env_id": payload["env_id"],
        "class_path": payload["class_path"],
        "kwargs": payload["kwargs"],
        "timesteps": int(payload["timesteps"]),
        "model": payload["model_relpath"],
    }


def nominal_record(model: Any, payload: Mapping[str, Any]) -> tuple[dict[str, Any], float]:
    """The nominal return a training cell's payload asks for (``nominal_episodes`` on ``nominal_seed``).

    :param model: the trained model
    :param payload: the training cell's payload
    :return: ``({"nominal_rewards", "nominal_lengths", "nominal_seed"} or {} for 0 episodes, seconds spent)``
    """
    if int(payload.get("nominal_episodes", 0)) <= 0:
        return {}, 0.0
    t0 = time.perf_counter()
    vec_env = make_eval_env(str(payload["env_id"]))
    rewards, lengths = evaluate_episodes(
        model, vec_env, int(payload["nominal_episodes"]), int(payload["nominal_seed"])
    )
    vec_env.close()
    record = {
        "nominal_rewards": rewards,
        "nominal_lengths": lengths,
        "nominal_seed": int(payload["nominal_seed"]),
    }
    return record, time.perf_counter() - t0


def _save_model_bytes(model: Any) -> bytes:
    import io

    stream = io.BytesIO()
    model.save(stream)
    return stream.getvalue()


def _cached_model(key: str, class_path: str, source: str | bytes) -> Any:
    from sb3_uduc.evaluation.saved_models import load_model

    if key not in _MODEL_CACHE:
        while len(_MODEL_CACHE) >= _MODEL_CACHE_SIZE:
            _MODEL_CACHE.pop(next(iter(_MODEL_CACHE)))
        _MODEL_CACHE[key] = load_model(class_path, source)
    return _MODEL_CACHE[key]


def run_eval_cell(payload: Mapping[str, Any], model_bytes: bytes | None = None) -> dict[str, Any]:
    """Evaluate one trained model on one perturbed task.

    :param payload: ``algo``, ``seed``, ``param``, ``value``, ``env_id`` (perturbed), ``class_path``,
        ``model_path``, ``model_key`` (cache key, changes when the model file changes), ``episodes``,
        ``eval_seed``
    :param model_bytes: the model zip (Ray backend); ``None`` = read ``model_path``
    :return: the result row with the episode rewards and lengths
    """
    init_worker()
    start = time.perf_counter()
    source: str | bytes = model_bytes if model_bytes is not None else str(payload["model_path"])
    model = _cached_model(str(payload["model_key"]), str(payload["class_path"]), source)
    env_id = str(payload["env_id"])
    vec_env = make_eval_env(env_id)
    rewards, lengths = evaluate_episodes(model, vec_env, int(payload["episodes"]), int(payload["eval_seed"]))
    vec_env.close()
    return {
        "kind": "eval",
        "algo": payload["algo"],
        "seed": int(payload["seed"]),
        "param": payload["param"],
        "value": float(payload["value"]),
        "env_id": env_id,
        "eval_seed": int(payload["eval_seed"]),
        "episode_rewards": rewards,
        "episode_lengths": lengths,
        "wall_s": round(time.perf_counter() - start, 3),
        "code": code_version(),
        "cpu": cpu_model(),
    }


def run_cell(payload: Mapping[str, Any], model_bytes: bytes | None = None) -> dict[str, Any]:
    """Run a training or an evaluation cell (dispatch on ``payload["kind"]``).

    Optional failure injection for tests and resume drills: when the environment variable
    ``SB3_UDUC_FAIL_CELL`` equals the cell's key, the cell raises ``RuntimeError``.

    :param payload: a training or evaluation payload
    :param model_bytes: evaluation cells only: the model zip (Ray backend)
    :return: the result row
    """
    if os.environ.get("SB3_UDUC_FAIL_CELL") == cell_key(payload):
        raise RuntimeError(f"injected failure in cell {cell_key(payload)} (SB3_UDUC_FAIL_CELL)")
    if payload["kind"] == "train":
        return run_train_cell(payload)
    return run_eval_cell(payload, model_bytes)
