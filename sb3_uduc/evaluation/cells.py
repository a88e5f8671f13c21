"""The two kinds of sweep cells, the functions that run them (in any worker process) and the JSONL store.

* A **training cell** ``(algo, seed)`` trains one model on the nominal task and saves it.
* An **evaluation cell** ``(algo, seed, param, value)`` runs ``n_episodes`` deterministic episodes of that
  model on the perturbed task ID with :func:`stable_baselines3.common.evaluation.evaluate_policy`.

Cell functions take and return plain JSON-serializable dicts (the *payload* and the *row*), so the same
functions run in-process, in a ``spawn`` process pool or as Ray tasks. The driver is the only writer of the
results file: one JSON line per finished cell, appended with flush + fsync, so a killed sweep leaves at worst
one torn last line, which :class:`CellStore` drops on the next start.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sb3_uduc.allocator import tune_malloc_from_env

__all__ = [
    "CellStore",
    "atomic_write_bytes",
    "cell_key",
    "eval_seed",
    "init_worker",
    "run_cell",
    "run_eval_cell",
    "run_train_cell",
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
    import sb3_uduc  # noqa: F401  (registers the UDUC/... IDs)

    _WORKER_READY = True


def cell_key(row: Mapping[str, Any]) -> str:
    """Identity of a cell, from a payload or a result row.

    :param row: a dict with ``kind``, ``algo``, ``seed`` and, for evaluation cells, ``env_id``
    :return: ``"train/<algo>/<seed>"`` or ``"eval/<algo>/<seed>/<env_id>"``
    """
    if row["kind"] == "train":
        return f"train/{row['algo']}/{row['seed']}"
    return f"eval/{row['algo']}/{row['seed']}/{row['env_id']}"


def eval_seed(base_seed: int, train_seed: int, param_index: int, value_index: int) -> int:
    """Environment seed of one evaluation cell (the same for every algorithm: common random numbers).

    :param base_seed: sweep-wide evaluation seed
    :param train_seed: seed of the trained model
    :param param_index: index of the parameter in the task's parameter list
    :param value_index: index of the value in the parameter's grid
    :return: a 31-bit seed
    """
    seq = np.random.SeedSequence([base_seed, train_seed, param_index, value_index])
    return int(seq.generate_state(1, dtype=np.uint32)[0] >> 1)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def run_train_cell(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Train one model on the nominal task and save it.

    :param payload: ``algo``, ``seed``, ``env_id`` (nominal), ``class_path``, ``kwargs`` (constructor keyword
        arguments incl. ``policy``), ``timesteps``, ``model_path`` (absolute) and ``return_bytes`` (return the
        zip in the row's ``model_bytes`` instead of writing ``model_path``: for Ray workers without the
        results folder)
    :return: the result row (JSON-serializable except ``model_bytes``)
    """
    init_worker()
    from stable_baselines3.common.monitor import Monitor

    from sb3_uduc.envs import make_env
    from sb3_uduc.evaluation.algorithms import get_algorithm

    start = time.perf_counter()
    spec = get_algorithm(payload["algo"])
    kwargs = copy.deepcopy(dict(payload["kwargs"]))  # SB3 edits policy_kwargs in place
    policy = kwargs.pop("policy", "MlpPolicy")
    if spec.model_based:
        kwargs["zoo_variant"] = None  # the payload holds the complete, already resolved settings
    env = Monitor(make_env(payload["env_id"]))
    model = spec.load_class()(policy, env, seed=int(payload["seed"]), verbose=0, device="cpu", **kwargs)
    model.learn(total_timesteps=int(payload["timesteps"]), progress_bar=False)
    ep_rewards = [float(r) for r in env.get_episode_rewards()]
    env.close()
    buffer = _save_model_bytes(model)
    row: dict[str, Any] = {
        "kind": "train",
        "algo": payload["algo"],
        "seed": int(payload["seed"]),
        "env_id": payload["env_id"],
        "class_path": payload["class_path"],
        "kwargs": payload["kwargs"],
        "timesteps": int(payload["timesteps"]),
        "model": payload["model_relpath"],
        "train_episodes": len(ep_rewards),
        "last_train_reward": ep_rewards[-1] if ep_rewards else None,
        "model_sha256": hashlib.sha256(buffer).hexdigest(),
        "wall_s": round(time.perf_counter() - start, 3),
    }
    if payload.get("return_bytes"):
        row["model_bytes"] = buffer
    else:
        atomic_write_bytes(Path(payload["model_path"]), buffer)
    return row


def _save_model_bytes(model: Any) -> bytes:
    import io

    stream = io.BytesIO()
    model.save(stream)
    return stream.getvalue()


def _cached_model(key: str, class_path: str, source: str | bytes) -> Any:
    from sb3_uduc.evaluation.algorithms import load_model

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
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_uduc.envs import make_env

    start = time.perf_counter()
    source: str | bytes = model_bytes if model_bytes is not None else str(payload["model_path"])
    model = _cached_model(str(payload["model_key"]), str(payload["class_path"]), source)
    env_id = str(payload["env_id"])
    vec_env = DummyVecEnv([lambda: Monitor(make_env(env_id))])
    vec_env.seed(int(payload["eval_seed"]))
    rewards, lengths = evaluate_policy(
        model,
        vec_env,
        n_eval_episodes=int(payload["episodes"]),
        deterministic=True,
        return_episode_rewards=True,
        warn=False,
    )
    vec_env.close()
    return {
        "kind": "eval",
        "algo": payload["algo"],
        "seed": int(payload["seed"]),
        "param": payload["param"],
        "value": float(payload["value"]),
        "env_id": env_id,
        "eval_seed": int(payload["eval_seed"]),
        "episode_rewards": [float(r) for r in rewards],  # type: ignore[union-attr]
        "episode_lengths": [int(n) for n in lengths],  # type: ignore[union-attr]
        "wall_s": round(time.perf_counter() - start, 3),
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


class CellStore:
    """Append-only JSONL file of finished cells (one complete line per cell; the driver is the only writer).

    On open, rows already there are loaded; a torn last line (a kill in the middle of a write) is cut off
    so that the next append starts on a clean line. Rows with a key seen before are ignored (first wins).

    :param path: the ``cells.jsonl`` file (created when missing)
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rows: dict[str, dict[str, Any]] = {}
        self.repaired = False
        self._load()

    def _load(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        good_end = 0
        pos = 0
        while pos < len(data):
            nl = data.find(b"\n", pos)
            if nl < 0:
                break  # torn last line: no newline
            line = data[pos:nl]
            try:
                row = json.loads(line) if line.strip() else None
            except json.JSONDecodeError:
                # A garbled line in the middle cannot come from a kill; stop trusting the rest.
                break
            if row is not None:
                self.rows.setdefault(cell_key(row), row)
            pos = good_end = nl + 1
        if good_end < len(data):
            with open(self.path, "r+b") as fh:
                fh.truncate(good_end)
                fh.flush()
                os.fsync(fh.fileno())
            self.repaired = True

    def __contains__(self, key: object) -> bool:
        return key in self.rows

    def __len__(self) -> int:
        return len(self.rows)

    def append(self, row: Mapping[str, Any]) -> None:
        """Record one finished cell (one line, flushed and fsync-ed before returning).

        :param row: the result row (JSON-serializable)
        """
        key = cell_key(row)
        if key in self.rows:
            return
        line = json.dumps(row, sort_keys=True, separators=(",", ":")) + "\n"
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
        self.rows[key] = dict(row)

    def of_kind(self, kind: str) -> Iterable[dict[str, Any]]:
        """Rows of one kind, in key order.

        :param kind: ``"train"`` or ``"eval"``
        :return: the rows
        """
        return (self.rows[k] for k in sorted(self.rows) if self.rows[k]["kind"] == kind)
