"""The settings of a sweep (:class:`SweepConfig`) and their construction and checks (:func:`make_config`).

A configuration starts from a preset or a YAML file (:mod:`sb3_uduc.evaluation.presets`) plus explicit
settings (the command line's options); :func:`make_config` checks everything before anything runs (task,
parameters, algorithms, counts, hyperparameters, DR ranges) and resolves the report settings
(``nominal_threshold``, ``alt_quantile``). :func:`sb3_uduc.evaluation.plan.make_plan` expands it into cells.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from sb3_uduc.envs import TaskSpec, get_task, is_uduc_id, parse_env_id
from sb3_uduc.envs.randomized.dr_ranges import (
    DEFAULT_DR_RANGE,
    DR_RANGE_NAMES,
    DRRangeError,
    resolve_dr_ranges,
)
from sb3_uduc.evaluation.algorithm_hyperparams import check_overrides
from sb3_uduc.evaluation.algorithms import ALGORITHMS, validate_algorithms
from sb3_uduc.evaluation.presets import hyperparams_of, load_preset
from sb3_uduc.evaluation.report_context import resolve_alt_quantile, resolve_threshold

__all__ = ["SweepConfig", "make_config", "training_task"]


@dataclass(frozen=True)
class SweepConfig:
    """Everything that defines a sweep's cells.

    :param task: task name, alias or base ID (``walker_stand``, ``UDUC/WalkerStand-v0``)
    :param algos: algorithm registry names (:data:`sb3_uduc.evaluation.algorithms.ALGORITHMS`)
    :param seeds: training seeds (one training cell per algorithm and seed)
    :param episodes: evaluation episodes per evaluation cell
    :param grid_points: values per parameter: ``np.linspace(lo, hi, grid_points)`` over Table 1's test range
        (20 = the paper's grid)
    :param params: perturbed parameters (full or short names); empty = all of the task's
    :param timesteps: training steps per training cell; ``None`` = the zoo config's ``n_timesteps``
    :param zoo_variant: zoo config variant (``None`` = the CPU-sized default entry, ``"paper"`` = Table 4)
    :param hyperparams: constructor keyword arguments overriding the zoo config (each algorithm takes the keys
        it accepts: model options do not apply to ``sac``); explicit ``hyperparams`` given to
        :func:`make_config` are merged into the preset's
    :param eval_seed: base of the per-cell evaluation seeds
    :param range_convention: test-range convention of :meth:`sb3_uduc.envs.ParamSpec.test_grid`
    :param model_path: evaluate this saved model instead of training (then ``algos``/``seeds`` are ignored)
    :param model_class: class of ``model_path``: ``"auto"`` or ``"module:Class"``
    :param env_id: training environment of ``model_path`` (default: the task's base ID)
    :param preset: name of the preset it started from (informational)
    :param nominal_episodes: deterministic episodes on the training env after training, recorded in the
        training row as the nominal return (0 = none)
    :param train_eval_freq: record a training curve: every this many env steps, ``train_eval_episodes``
        deterministic episodes on a copy of the training env (0 = no curve). Cost: ``timesteps /
        train_eval_freq * train_eval_episodes`` episodes per training cell (walker, 2e4 steps, every 2000
        steps, 5 episodes: 50 episodes, about 30 s)
    :param train_eval_episodes: episodes per training-curve point
    :param nominal_threshold: flag training cells whose nominal median return is below it ("did not learn the
        nominal task"): a return, ``"auto"`` (600 on walker_stand, none elsewhere:
        :data:`sb3_uduc.evaluation.report_context.NOMINAL_THRESHOLDS`) or ``None`` / ``"none"`` (no flags);
        :func:`make_config` resolves ``"auto"``. A report setting: it does not change the cells
    :param alt_quantile: also report the Robust-AUC of this quantile curve of the pooled episodes (e.g. 0.1);
        the median curve stays the headline; ``None`` / ``"none"`` = not reported. A report setting
    :param bootstrap_resamples: resamples of the paired-difference bootstrap (a report setting)
    :param bootstrap_seed: seed of that bootstrap (a report setting)
    :param dr_ranges: training ranges of the domain-randomization algorithms (``sac-dr``, ``nll-dr``,
        ``uduc-dr``): ``"narrow"`` (default: a third of each test range around the nominal value), ``"wide"``
        (Table 1's whole test range) or a mapping parameter -> ``(lo, hi)`` / ``(lo, hi, "log")``; see
        :mod:`sb3_uduc.envs.randomized.dr_ranges` for the numbers. Only used (and only part of the fingerprint) when the
        sweep has such an algorithm
    """

    task: str = "walker_stand"
    algos: tuple[str, ...] = ("nll", "uduc", "sac")
    seeds: tuple[int, ...] = (0,)
    episodes: int = 3
    grid_points: int = 5
    params: tuple[str, ...] = ()
    timesteps: int | None = None
    zoo_variant: str | None = None
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    eval_seed: int = 0
    range_convention: str = "paper"
    model_path: str | None = None
    model_class: str = "auto"
    env_id: str | None = None
    preset: str = "custom"
    nominal_episodes: int = 10
    train_eval_freq: int = 0
    train_eval_episodes: int = 5
    nominal_threshold: float | str | None = "auto"
    alt_quantile: float | str | None = None
    bootstrap_resamples: int = 10_000
    bootstrap_seed: int = 0
    dr_ranges: str | Mapping[str, Any] = DEFAULT_DR_RANGE

    def to_dict(self) -> dict[str, Any]:
        """JSON-serializable form.

        :return: the fields as a dict (tuples as lists)
        """
        d = asdict(self)
        d["hyperparams"] = dict(self.hyperparams)
        if isinstance(self.dr_ranges, Mapping):
            d["dr_ranges"] = {k: list(v) for k, v in self.dr_ranges.items()}
        return json.loads(json.dumps(d))

    @property
    def randomized_algos(self) -> tuple[str, ...]:
        """The algorithms of the sweep that train with domain randomization (none for a user model)."""
        if self.model_path:
            return ()
        return tuple(a for a in self.algos if a in ALGORITHMS and ALGORITHMS[a].randomized)


def make_config(preset: str = "default", **overrides: Any) -> SweepConfig:
    """Build and validate a sweep configuration from a preset plus explicit settings.

    :param preset: a :data:`~sb3_uduc.evaluation.presets.PRESETS` name or a YAML file of :class:`SweepConfig`
        fields (optionally ``base: <preset>``)
    :param overrides: :class:`SweepConfig` fields; ``None`` values are ignored (= keep the preset's: pass
        ``"none"`` to switch ``nominal_threshold`` / ``alt_quantile`` off); ``hyperparams`` are merged into the
        preset's (a key given here replaces the preset's value)
    :return: the validated configuration (``nominal_threshold`` and ``alt_quantile`` resolved to a number or
        ``None``)
    :raises sb3_uduc.evaluation.presets.UnknownPresetError: unknown preset
    :raises ValueError: unknown task/parameter (:class:`sb3_uduc.envs.EnvSpecError`), bad counts, hyperparameters
        that no algorithm of the sweep takes or invalid values
        (:class:`~sb3_uduc.hyperparams.HyperparameterError`), ``hyperparams`` together with ``model_path``
    :raises sb3_uduc.evaluation.algorithms.UnknownAlgorithmError: unknown algorithm
    """
    values = load_preset(preset)
    given = {k: v for k, v in overrides.items() if v is not None}
    explicit: dict[str, Any] = {}
    if "hyperparams" in values:
        values["hyperparams"] = hyperparams_of(values, f"sweep config {preset!r}")
    if "hyperparams" in given:
        if given.get("model_path") or values.get("model_path"):
            raise ValueError(
                "hyperparams are for training; --model evaluates a saved model as it is (drop --hyperparams)"
            )
        explicit = hyperparams_of(given, "hyperparams override")
        given["hyperparams"] = {**values.get("hyperparams", {}), **explicit}  # merge, key by key
    values.update(given)
    valid = set(SweepConfig.__dataclass_fields__)
    unknown = sorted(set(values) - valid)
    if unknown:
        raise ValueError(f"unknown sweep setting(s) {unknown}; valid: {', '.join(sorted(valid))}")
    if isinstance(values.get("seeds"), int):
        values["seeds"] = tuple(range(int(values["seeds"])))
    for key in ("algos", "seeds", "params"):
        if key in values:
            values[key] = tuple(values[key])
    values.setdefault("preset", str(preset))
    cfg = SweepConfig(**values)
    task = training_task(cfg)
    params = tuple(task.param(p).name for p in cfg.params) if cfg.params else ()
    algos = cfg.algos if cfg.model_path else tuple(validate_algorithms(cfg.algos))
    if cfg.episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {cfg.episodes}")
    if cfg.grid_points < 2:
        raise ValueError(f"grid_points must be >= 2 (Robust-AUC needs two values), got {cfg.grid_points}")
    if not cfg.seeds and not cfg.model_path:
        raise ValueError(f"seeds must hold at least one training seed, got {cfg.seeds!r}")
    if cfg.timesteps is not None and cfg.timesteps < 1:
        raise ValueError(f"timesteps must be >= 1, got {cfg.timesteps}")
    if cfg.model_path and not Path(cfg.model_path).is_file():
        raise FileNotFoundError(f"--model {cfg.model_path!r}: no such file")
    for name, low in (("nominal_episodes", 0), ("train_eval_freq", 0), ("train_eval_episodes", 1)):
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if isinstance(cfg.bootstrap_resamples, bool) or not (
        isinstance(cfg.bootstrap_resamples, int) and cfg.bootstrap_resamples >= 1
    ):
        raise ValueError(f"bootstrap_resamples must be an integer >= 1, got {cfg.bootstrap_resamples!r}")
    threshold = resolve_threshold(cfg.nominal_threshold, task)
    alt_quantile = resolve_alt_quantile(cfg.alt_quantile)
    if not cfg.model_path:
        check_overrides(explicit, algos)  # an explicit key is taken by one of this sweep's algorithms
        check_overrides(cfg.hyperparams)  # the preset's by some algorithm (no typos)
    cfg = replace(
        cfg,
        task=task.name,
        params=params,
        algos=algos,
        seeds=tuple(int(s) for s in cfg.seeds),
        nominal_threshold=threshold,
        alt_quantile=alt_quantile,
    )
    return replace(cfg, dr_ranges=_check_dr_ranges(cfg, task))


def _check_dr_ranges(cfg: SweepConfig, task: TaskSpec) -> str | dict[str, list[Any]]:
    """The ``dr_ranges`` setting, checked before anything runs: a known name (resolved against the task when
    the sweep has DR algorithms) or a mapping (always checked against the task, returned canonical)."""
    value = cfg.dr_ranges
    if isinstance(value, str) and value not in DR_RANGE_NAMES:
        raise DRRangeError(
            f"dr_ranges: unknown DR range name {value!r}; valid names: {', '.join(DR_RANGE_NAMES)} (or a "
            "mapping parameter -> (lo, hi[, 'log']))"
        )
    if isinstance(value, str) and not cfg.randomized_algos:
        return value  # not used: a task without named ranges (humanoid) may keep the default name
    resolved = resolve_dr_ranges(task, value, fixed=_training_fixed(cfg))
    return value if isinstance(value, str) else resolved


def _training_fixed(cfg: SweepConfig) -> dict[str, float]:
    """Parameters the sweep's training env ID fixes (only a user model's ``env_id`` can fix any)."""
    return dict(parse_env_id(cfg.env_id)[1]) if cfg.env_id else {}


def training_task(cfg: SweepConfig) -> TaskSpec:
    """The task a sweep trains on: that of a user model's ``env_id``, else that of ``task``.

    :param cfg: the configuration
    :return: the task spec
    :raises ValueError: for an unknown task or env ID (:class:`sb3_uduc.envs.EnvSpecError`)
    """
    if cfg.env_id:
        return parse_env_id(cfg.env_id)[0]
    try:
        return get_task(cfg.task)
    except ValueError:
        if not is_uduc_id(cfg.task):  # no suite ID either: the task's error, with its "did you mean"
            raise
        return parse_env_id(cfg.task)[0]
