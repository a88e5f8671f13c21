"""The two kinds of sweep cells, the functions that run them (in any worker process) and the JSONL store.

* A **training cell** ``(algo, seed)`` trains one model on the nominal task and saves it. Its row also
  records the model's **nominal return** (``nominal_rewards``: ``nominal_episodes`` deterministic episodes on
  the training env, after training) and, with ``train_eval_freq > 0``, a **training curve**
  (``train_curve``: every ``train_eval_freq`` env steps, ``train_eval_episodes`` deterministic episodes on a
  separate copy of the training env). A domain-randomization cell (payload ``randomize``: the ``*-dr``
  algorithms) trains on ``make_env(env_id, randomize=...)`` (:func:`make_train_env`) and records the ranges
  in its row (``randomize``); its nominal return and training curve are still played on the nominal,
  unrandomized ``env_id``, like every other cell's.
* An **evaluation cell** ``(algo, seed, param, value)`` runs ``n_episodes`` deterministic episodes of that
  model on the perturbed task ID.

All of these episodes are played by :func:`evaluate_episodes` (``evaluate_policy`` on a seeded one-env
``DummyVecEnv``), with seeds that depend on the training seed and the cell but not on the algorithm
(:func:`eval_seed`, :func:`nominal_seed`, :func:`train_curve_seed`): every algorithm meets the same initial
states (common random numbers), and a training curve replays the same initial states at every point.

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
    "TrainingCurveCallback",
    "atomic_write_bytes",
    "cell_key",
    "eval_seed",
    "evaluate_episodes",
    "init_worker",
    "make_eval_env",
    "make_train_env",
    "nominal_seed",
    "read_rows",
    "run_cell",
    "run_eval_cell",
    "run_train_cell",
    "train_curve_seed",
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


def nominal_seed(base_seed: int, train_seed: int) -> int:
    """Environment seed of a training cell's nominal-return episodes (the same for every algorithm).

    :param base_seed: sweep-wide evaluation seed
    :param train_seed: seed of the trained model
    :return: a 31-bit seed, independent of the :func:`eval_seed` stream
    """
    seq = np.random.SeedSequence([base_seed, train_seed], spawn_key=(1,))
    return int(seq.generate_state(1, dtype=np.uint32)[0] >> 1)


def train_curve_seed(base_seed: int, train_seed: int) -> int:
    """Environment seed of a training curve's episodes (the same at every point and for every algorithm).

    :param base_seed: sweep-wide evaluation seed
    :param train_seed: seed of the model being trained
    :return: a 31-bit seed, independent of the :func:`eval_seed` and :func:`nominal_seed` streams
    """
    seq = np.random.SeedSequence([base_seed, train_seed], spawn_key=(2,))
    return int(seq.generate_state(1, dtype=np.uint32)[0] >> 1)


def make_eval_env(env_id: str) -> Any:
    """The evaluation env of :func:`evaluate_episodes`: one monitored env in a ``DummyVecEnv``.

    :param env_id: environment ID
    :return: the vectorized env (close it when done)
    """
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_uduc.envs import make_env

    return DummyVecEnv([lambda: Monitor(make_env(env_id))])


def make_train_env(env_id: str, randomize: Mapping[str, Any] | None = None) -> Any:
    """The training env of a training cell: the nominal task, or its domain-randomized version.

    :param env_id: the (nominal) training environment ID
    :param randomize: ``None`` (train on ``env_id``) or the cell's DR ranges, full parameter name ->
        ``[lo, hi, distribution]`` (:func:`sb3_uduc.evaluation.dr.resolve_dr_ranges`): a
        :class:`~sb3_uduc.envs.randomized.RandomizedEnv` that draws new physics at every reset
    :return: the env wrapped in a ``Monitor`` (close it when done)
    """
    from stable_baselines3.common.monitor import Monitor

    from sb3_uduc.envs import make_env

    if randomize:
        return Monitor(make_env(env_id, randomize={k: tuple(v) for k, v in randomize.items()}))
    return Monitor(make_env(env_id))


def evaluate_episodes(model: Any, vec_env: Any, n_episodes: int, seed: int) -> tuple[list[float], list[int]]:
    """Play deterministic episodes: the env is re-seeded first, so the same seed replays the same starts.

    :param model: an SB3 model (``predict``)
    :param vec_env: a one-env vectorized env (:func:`make_eval_env`)
    :param n_episodes: number of episodes
    :param seed: environment seed
    :return: ``(episode rewards, episode lengths)``
    """
    from stable_baselines3.common.evaluation import evaluate_policy

    vec_env.seed(int(seed))
    rewards, lengths = evaluate_policy(
        model,
        vec_env,
        n_eval_episodes=int(n_episodes),
        deterministic=True,
        return_episode_rewards=True,
        warn=False,
    )
    return [float(r) for r in rewards], [int(n) for n in lengths]  # type: ignore[union-attr]


class TrainingCurveCallback:
    """Records a training curve: every ``freq`` env steps, ``n_episodes`` deterministic seeded episodes.

    Built lazily as a :class:`stable_baselines3.common.callbacks.BaseCallback` by :meth:`callback` (this
    module imports no SB3 at import time). The episodes run on a separate copy of the training env, so the
    training env and its random state are untouched.

    :param env_id: the training environment ID
    :param freq: env steps between two evaluations (> 0)
    :param n_episodes: episodes per evaluation
    :param seed: environment seed of every evaluation (:func:`train_curve_seed`)
    """

    def __init__(self, env_id: str, freq: int, n_episodes: int, seed: int) -> None:
        self.env_id = env_id
        self.freq = int(freq)
        self.n_episodes = int(n_episodes)
        self.seed = int(seed)
        self.timesteps: list[int] = []
        self.rewards: list[list[float]] = []
        self.eval_s = 0.0

    def callback(self) -> Any:
        """The SB3 callback to pass to ``learn``.

        :return: a ``BaseCallback`` that fills :attr:`timesteps` and :attr:`rewards`
        """
        from stable_baselines3.common.callbacks import BaseCallback

        recorder = self

        class _Callback(BaseCallback):
            def _on_training_start(self) -> None:
                self._env = make_eval_env(recorder.env_id)

            def _on_step(self) -> bool:
                if self.num_timesteps % recorder.freq == 0:
                    start = time.perf_counter()
                    rewards, _ = evaluate_episodes(self.model, self._env, recorder.n_episodes, recorder.seed)
                    recorder.timesteps.append(int(self.num_timesteps))
                    recorder.rewards.append(rewards)
                    recorder.eval_s += time.perf_counter() - start
                return True

            def _on_training_end(self) -> None:
                self._env.close()

        return _Callback()

    def record(self) -> dict[str, Any]:
        """The curve as stored in the training row (``train_curve``).

        :return: ``{"freq", "episodes", "seed", "timesteps", "rewards", "eval_s"}``
        """
        return {
            "freq": self.freq,
            "episodes": self.n_episodes,
            "seed": self.seed,
            "timesteps": list(self.timesteps),
            "rewards": [list(r) for r in self.rewards],
            "eval_s": round(self.eval_s, 3),
        }


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def run_train_cell(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Train one model on the nominal task (or its domain-randomized version) and save it.

    :param payload: ``algo``, ``seed``, ``env_id`` (nominal), ``class_path``, ``kwargs`` (constructor keyword
        arguments incl. ``policy``), ``timesteps``, ``model_path`` (absolute) and ``return_bytes`` (return the
        zip in the row's ``model_bytes`` instead of writing ``model_path``: for Ray workers without the
        results folder); optional ``nominal_episodes`` and ``nominal_seed`` (nominal return after training;
        0 episodes = none), ``train_eval_freq``, ``train_eval_episodes`` and ``train_eval_seed`` (training
        curve; freq 0 = none); optional ``randomize`` (DR ranges: train on the randomized ``env_id``, see
        :func:`make_train_env`; the nominal return and the curve stay on the nominal ``env_id``)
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
    nominal: dict[str, Any] = {}
    if int(payload.get("nominal_episodes", 0)) > 0:
        t0 = time.perf_counter()
        vec_env = make_eval_env(env_id)
        rewards, lengths = evaluate_episodes(
            model, vec_env, int(payload["nominal_episodes"]), int(payload["nominal_seed"])
        )
        vec_env.close()
        eval_s += time.perf_counter() - t0
        nominal = {
            "nominal_rewards": rewards,
            "nominal_lengths": lengths,
            "nominal_seed": int(payload["nominal_seed"]),
        }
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
        **({"randomize": randomize} if randomize else {}),
        **nominal,
        "wall_s": round(time.perf_counter() - start, 3),
        "eval_s": round(eval_s, 3),
    }
    if curve is not None:
        row["train_curve"] = curve.record()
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


def _parse_rows(data: bytes) -> tuple[dict[str, dict[str, Any]], int]:
    """Rows of a ``cells.jsonl`` (first of a key wins) and the end of its last complete, valid line."""
    rows: dict[str, dict[str, Any]] = {}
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
            rows.setdefault(cell_key(row), row)
        pos = good_end = nl + 1
    return rows, good_end


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``cells.jsonl``, read only (a torn last line is skipped, the file is not repaired: safe
    while a sweep is appending to it).

    :param path: the file
    :return: the rows, in key order
    :raises FileNotFoundError: when the file does not exist
    """
    rows, _ = _parse_rows(Path(path).read_bytes())
    return [rows[k] for k in sorted(rows)]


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
        self.rows, good_end = _parse_rows(data)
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
