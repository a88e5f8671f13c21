"""The cells of a sweep before anything runs (:func:`make_plan`), its fingerprint and its hyperparameters.

:func:`make_plan` expands a :class:`~sb3_uduc.evaluation.sweep_config.SweepConfig` into the payloads of its
training cells ``(algo, seed)`` and evaluation cells ``(algo, seed, param, value)``, keyed by
:func:`~sb3_uduc.evaluation.cell_store.cell_key`; the zoo hyperparameters are resolved here
(:func:`~sb3_uduc.evaluation.algorithm_hyperparams.resolve_hyperparams`), so a payload holds everything its
cell needs. :func:`sweep_fingerprint` is the part of the settings that changes the content of cells (a results
folder records it in ``sweep.json``); :func:`effective_hyperparams` the settings every algorithm trains with.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_uduc.envs import TaskSpec, format_env_id, parse_env_id
from sb3_uduc.envs.randomized.dr_ranges import resolve_dr_ranges
from sb3_uduc.evaluation.algorithm_hyperparams import resolve_hyperparams
from sb3_uduc.evaluation.algorithms import get_algorithm
from sb3_uduc.evaluation.cell_store import cell_key
from sb3_uduc.evaluation.episodes import eval_seed, nominal_seed, train_curve_seed
from sb3_uduc.evaluation.report_context import USER_MODEL, task_grid
from sb3_uduc.evaluation.sweep_config import SweepConfig, training_task

__all__ = [
    "USER_MODEL",
    "SweepPlan",
    "effective_hyperparams",
    "hyperparams_rich_table",
    "make_plan",
    "sweep_fingerprint",
]


@dataclass
class SweepPlan:
    """The cells of a sweep, before anything runs.

    :param config: the configuration
    :param task: the task spec
    :param nominal_env_id: training environment ID
    :param nominal: parameter -> training value (dashed lines)
    :param grid: parameter -> tested values (canonical, as in the env IDs)
    :param algos: algorithms (or ``["model"]`` for a user model)
    :param train: training payloads by cell key (empty for a user model)
    :param evals: evaluation payloads by cell key
    :param labels: algorithm -> legend label
    :param dr_ranges: the resolved DR training ranges (full parameter name -> ``[lo, hi, distribution]``) when
        the sweep has domain-randomization algorithms, else ``None``
    """

    config: SweepConfig
    task: TaskSpec
    nominal_env_id: str
    nominal: dict[str, float]
    grid: dict[str, list[float]]
    algos: list[str]
    train: dict[str, dict[str, Any]]
    evals: dict[str, dict[str, Any]]
    labels: dict[str, str]
    dr_ranges: dict[str, list[Any]] | None = None

    @property
    def params(self) -> list[str]:
        """The perturbed parameters, in the task's order."""
        return list(self.grid)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def make_plan(config: SweepConfig) -> SweepPlan:
    """Expand a configuration into its training and evaluation cells (resolving the zoo hyperparameters).

    :param config: a configuration from :func:`~sb3_uduc.evaluation.sweep_config.make_config`
    :return: the plan
    """
    task = training_task(config)
    nominal_env_id = config.env_id or task.base_id
    base_params = parse_env_id(nominal_env_id)[1] if config.env_id else {}
    nominal = {name: base_params.get(name, p.nominal) for name, p in task.params.items()}
    grid = task_grid(task, list(config.params), config.grid_points, config.range_convention)
    train: dict[str, dict[str, Any]] = {}
    evals: dict[str, dict[str, Any]] = {}
    labels: dict[str, str] = {}
    dr_ranges = (
        resolve_dr_ranges(task, config.dr_ranges, fixed=base_params) if config.randomized_algos else None
    )
    if config.model_path:
        algos = [USER_MODEL]
        labels[USER_MODEL] = Path(config.model_path).stem
        sources = {(USER_MODEL, 0): (config.model_class, str(Path(config.model_path).resolve()))}
    else:
        algos = list(config.algos)
        sources = {}
        for algo in algos:
            spec = get_algorithm(algo)
            labels[algo] = spec.label
            kwargs, n_timesteps = resolve_hyperparams(
                algo, nominal_env_id, config.zoo_variant, config.hyperparams, config.timesteps
            )
            for seed in config.seeds:
                rel = f"models/{algo}-seed{seed}.zip"
                payload = {
                    "kind": "train",
                    "algo": algo,
                    "seed": seed,
                    "env_id": nominal_env_id,
                    "class_path": spec.class_path,
                    "kwargs": kwargs,
                    "timesteps": n_timesteps,
                    "model_relpath": rel,
                    "nominal_episodes": config.nominal_episodes,
                    "nominal_seed": nominal_seed(config.eval_seed, seed),
                    "train_eval_freq": config.train_eval_freq,
                    "train_eval_episodes": config.train_eval_episodes,
                    "train_eval_seed": train_curve_seed(config.eval_seed, seed),
                }
                if spec.randomized:
                    payload["randomize"] = dr_ranges
                train[cell_key(payload)] = payload
                sources[(algo, seed)] = (spec.class_path, rel)
    param_index = {name: i for i, name in enumerate(task.params)}
    for (algo, seed), (class_path, model_ref) in sources.items():
        for name, values in grid.items():
            for j, value in enumerate(values):
                env_id = format_env_id(task, {**base_params, name: value})
                payload = {
                    "kind": "eval",
                    "algo": algo,
                    "seed": seed,
                    "param": name,
                    "value": value,
                    "env_id": env_id,
                    "class_path": class_path,
                    "model_relpath": model_ref,
                    "episodes": config.episodes,
                    "eval_seed": eval_seed(config.eval_seed, seed, param_index[name], j),
                }
                evals[cell_key(payload)] = payload
    return SweepPlan(config, task, nominal_env_id, nominal, grid, algos, train, evals, labels, dr_ranges)


def effective_hyperparams(plan: SweepPlan) -> dict[str, dict[str, Any]]:
    """The hyperparameters each algorithm of the sweep is trained with (zoo entry + fixed + overrides).

    :param plan: the sweep plan
    :return: ``{algo: {"n_timesteps": ..., "policy": ..., **kwargs}}`` (empty for a user model)
    """
    out: dict[str, dict[str, Any]] = {}
    for payload in plan.train.values():
        if payload["algo"] not in out:
            out[payload["algo"]] = {"n_timesteps": payload["timesteps"], **payload["kwargs"]}
    return json.loads(json.dumps(out, default=str))


def hyperparams_rich_table(
    hyperparams: Mapping[str, Mapping[str, Any]],
    labels: Mapping[str, str] | None = None,
    overridden: Sequence[str] = (),
) -> Any:
    """The effective hyperparameters as a ``rich`` table: one row per key, one column per algorithm.

    :param hyperparams: :func:`effective_hyperparams`
    :param labels: algorithm -> column title (default: the algorithm name)
    :param overridden: keys set by the preset's or the command line's ``hyperparams`` (marked with ``*``)
    :return: a :class:`rich.table.Table`
    """
    from rich.table import Table

    table = Table(
        title="effective hyperparameters",
        caption="* set by hyperparams (preset or --hyperparams); - not taken by the algorithm",
    )
    table.add_column("hyperparameter", no_wrap=True)
    algos = list(hyperparams)
    for algo in algos:
        name = (labels or {}).get(algo, algo)
        table.add_column(name if name == algo else f"{algo} ({name})")
    keys = list(dict.fromkeys(k for algo in algos for k in hyperparams[algo]))
    for key in keys:
        cells = []
        for algo in algos:
            if key not in hyperparams[algo]:
                cells.append("[dim]-[/dim]")
                continue
            value = hyperparams[algo][key]
            cells.append(value if isinstance(value, str) else json.dumps(value, default=str))
        table.add_row(f"{key} *" if key in overridden else key, *cells)
    return table


def sweep_fingerprint(plan: SweepPlan) -> dict[str, Any]:
    """Settings that change the content of cells (algorithms, seeds and parameters may be added later; the
    report settings -- ``nominal_threshold``, ``alt_quantile``, bootstrap -- may change between runs).

    A results folder records it in ``sweep.json``; resuming with a different fingerprint is refused. The
    resolved DR ranges (``dr_ranges``) are part of it only when the sweep has domain-randomization
    algorithms (a sweep without them has the same fingerprint as before they existed); see
    :func:`sb3_uduc.evaluation.results_folder.check_folder` for how a folder without DR cells accepts them.

    :param plan: the sweep plan
    :return: JSON-serializable settings
    """
    cfg = plan.config
    fp: dict[str, Any] = {
        "task": plan.task.name,
        "env_id": plan.nominal_env_id,
        "episodes": cfg.episodes,
        "grid_points": cfg.grid_points,
        "range_convention": cfg.range_convention,
        "eval_seed": cfg.eval_seed,
        "zoo_variant": cfg.zoo_variant,
        "timesteps": cfg.timesteps,
        "hyperparams": dict(cfg.hyperparams),
        "nominal_episodes": cfg.nominal_episodes,
        "train_eval_freq": cfg.train_eval_freq,
        "train_eval_episodes": cfg.train_eval_episodes,
    }
    if plan.dr_ranges is not None:
        fp["dr_ranges"] = plan.dr_ranges
    if cfg.model_path:
        fp["model_sha256"] = _sha256_file(Path(cfg.model_path))
    return json.loads(json.dumps(fp))
