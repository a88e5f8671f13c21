"""The robustness sweep (paper Sections 4.1-4.2): train on the nominal task, test on perturbed ones, Robust-AUC.

A sweep is a set of **cells** (see :mod:`sb3_uduc.evaluation.cells`):

* training cells ``(algo, seed)``: train one model on the nominal task (zoo config), save ``models/<algo>-seed<seed>.zip``;
* evaluation cells ``(algo, seed, param, value)``: ``episodes`` deterministic episodes on the perturbed ID.

Training cells also record the model's nominal return (``nominal_episodes`` deterministic episodes on the
training env) and, with ``train_eval_freq > 0``, a training curve; the report flags algorithms whose seeds
stay below ``nominal_threshold`` on the nominal task ("did not learn": their robustness means nothing).

The driver (:func:`run_sweep`) submits every cell whose inputs exist to a backend (``local`` process pool,
``ray`` or ``serial``), appends one JSON line per finished cell to ``cells.jsonl``, and finally writes the
tables and figures of :mod:`sb3_uduc.evaluation.report` (``summary.csv``, ``robust_auc.csv``, ``paired.csv``,
``nominal.csv``, ``robust_auc.md``, ``curves.png``, ``training_curves.png``, ...), all computed from the rows
alone (``--report-only`` recomputes them from ``cells.jsonl``). Run again on the same folder, it skips every
cell that has a row, so an interrupted sweep resumes where it stopped and ends with the same files as an
uninterrupted one (every cell has its own seeds; tables are sorted and formatted with fixed decimals).

Domain randomization: the ``*-dr`` algorithms (``sac-dr``, ``nll-dr``, ``uduc-dr``) train on the task
randomized over the sweep's ``dr_ranges`` (default ``"narrow"``, see :mod:`sb3_uduc.evaluation.dr`); the
resolved ranges are part of the fingerprint and recorded in their training rows and payloads.

Presets (:data:`PRESETS`) are the named configurations of ``--config``: ``default`` (``make eval``: MBPO,
MBPO+UDUC and SAC on walker_stand, about 50 min on 2 cores, estimated), ``study`` (the CPU reproduction of the
paper's Fig. 5 on walker_stand: 5 algorithms x 3 seeds, about 5 h on 2 cores, estimated), ``dr`` (SAC, MBPO
and MBPO+UDUC each without and with domain randomization on walker_stand, 3 seeds, the study's grid: about
5 h on 2 cores, estimated), ``paper`` (the paper's protocol, for a GPU or a cluster) and ``tiny`` (a smoke
test in seconds).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from sb3_uduc.envs import TaskSpec, format_env_id, get_task, parse_env_id
from sb3_uduc.evaluation.aggregate import atomic_write_text
from sb3_uduc.evaluation.algorithms import (
    ALGORITHMS,
    check_model_env,
    check_overrides,
    get_algorithm,
    resolve_hyperparams,
    validate_algorithms,
)
from sb3_uduc.evaluation.backends import make_backend
from sb3_uduc.evaluation.cells import (
    CellStore,
    atomic_write_bytes,
    cell_key,
    eval_seed,
    nominal_seed,
    train_curve_seed,
)
from sb3_uduc.evaluation.dr import DEFAULT_DR_RANGE, DR_RANGE_NAMES, DRRangeError, resolve_dr_ranges
from sb3_uduc.evaluation.report import (
    Report,
    compute_report,
    context_from_plan,
    resolve_alt_quantile,
    resolve_threshold,
    robust_auc_rich_table,
    task_grid,
    write_report,
)

__all__ = [
    "PRESETS",
    "PRESET_ESTIMATES",
    "USER_MODEL",
    "SweepConfig",
    "SweepLockedError",
    "SweepMismatchError",
    "SweepPlan",
    "SweepResult",
    "UnknownPresetError",
    "effective_hyperparams",
    "hyperparams_rich_table",
    "make_config",
    "make_plan",
    "plan_report",
    "robust_auc_rich_table",
    "run_sweep",
    "sweep_fingerprint",
    "write_outputs",
]

#: name of the pseudo-algorithm of a user-supplied model (``--model``)
USER_MODEL = "model"


class UnknownPresetError(KeyError):
    """A ``--config`` name that is neither a preset nor a YAML file (the message lists the presets)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class SweepMismatchError(ValueError):
    """The results folder holds a sweep whose cells were computed with different settings."""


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
        :data:`sb3_uduc.evaluation.report.NOMINAL_THRESHOLDS`) or ``None`` / ``"none"`` (no flags);
        :func:`make_config` resolves ``"auto"``. A report setting: it does not change the cells
    :param alt_quantile: also report the Robust-AUC of this quantile curve of the pooled episodes (e.g. 0.1);
        the median curve stays the headline; ``None`` / ``"none"`` = not reported. A report setting
    :param bootstrap_resamples: resamples of the paired-difference bootstrap (a report setting)
    :param bootstrap_seed: seed of that bootstrap (a report setting)
    :param dr_ranges: training ranges of the domain-randomization algorithms (``sac-dr``, ``nll-dr``,
        ``uduc-dr``): ``"narrow"`` (default: a third of each test range around the nominal value), ``"wide"``
        (Table 1's whole test range) or a mapping parameter -> ``(lo, hi)`` / ``(lo, hi, "log")``; see
        :mod:`sb3_uduc.evaluation.dr` for the numbers. Only used (and only part of the fingerprint) when the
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


#: ``--config`` presets (times are estimates from the training runs' speed, see :data:`PRESET_ESTIMATES`):
#:
#: * ``default`` -- ``make eval``: walker_stand, MBPO, MBPO+UDUC and SAC (1 update/step), 1 seed, the CPU zoo
#:   entry (``UDUC/WalkerStand-v0@cpu``, 2e4 steps), all four parameters x 10 values x 10 episodes;
#: * ``study`` -- the CPU reproduction of the paper's Fig. 5: nll l2 fdiv uduc sac, 3 seeds, the same entry and
#:   grid, nominal threshold 600, the 10%-quantile Robust-AUC as the alternative reading;
#: * ``paper`` -- the paper's protocol (Table 1 grid of 20 values, 100 episodes, 5 seeds, Table 4
#:   hyperparameters, 2e5 steps): for a GPU or a cluster;
#: * ``dr`` -- domain randomization beside the single-environment learners: sac sac-dr nll nll-dr uduc
#:   uduc-dr on walker_stand, 3 seeds, the study's entry, grid, episodes and report settings, the ``narrow``
#:   DR range (``--dr-ranges wide`` for Table 1's whole test range);
#: * ``tiny`` -- a seconds-long smoke test on the cart-pole (``--quick``).
PRESETS: dict[str, dict[str, Any]] = {
    "default": {
        "task": "walker_stand",
        "algos": ("nll", "uduc", "sac"),
        "seeds": (0,),
        "episodes": 10,
        "grid_points": 10,
        "zoo_variant": "cpu",
        "train_eval_freq": 2000,
        "train_eval_episodes": 5,
    },
    "paper": {
        "task": "walker_stand",
        "algos": ("nll", "l2", "fdiv", "uduc"),
        "seeds": (0, 1, 2, 3, 4),
        "episodes": 100,
        "grid_points": 20,
        "zoo_variant": "paper",
        "train_eval_freq": 10000,
        "train_eval_episodes": 10,
    },
    "tiny": {
        "task": "cartpole_balance",
        "algos": ("sac",),
        "seeds": (0, 1),
        "episodes": 2,
        "grid_points": 2,
        "timesteps": 200,
        "nominal_episodes": 2,
        "train_eval_freq": 100,
        "train_eval_episodes": 1,
        "hyperparams": {"learning_starts": 50, "batch_size": 32, "policy_kwargs": {"net_arch": [16, 16]}},
    },
    "study": {
        "task": "walker_stand",
        "algos": ("nll", "l2", "fdiv", "uduc", "sac"),
        "seeds": (0, 1, 2),
        "episodes": 10,
        "grid_points": 10,
        "zoo_variant": "cpu",
        "train_eval_freq": 2000,
        "train_eval_episodes": 5,
        "nominal_threshold": 600.0,
        "alt_quantile": 0.1,
    },
    "dr": {
        "task": "walker_stand",
        "algos": ("sac", "sac-dr", "nll", "nll-dr", "uduc", "uduc-dr"),
        "seeds": (0, 1, 2),
        "episodes": 10,
        "grid_points": 10,
        "zoo_variant": "cpu",
        "train_eval_freq": 2000,
        "train_eval_episodes": 5,
        "nominal_threshold": 600.0,
        "alt_quantile": 0.1,
        "dr_ranges": "narrow",
    },
}

#: Estimated wall time of the walker presets on 2 cores with 2 workers (not measured end to end). From the
#: sample-efficiency runs on ``UDUC/WalkerStand-v0@cpu`` (2e4 steps, one core each): a SACWithModel cell
#: about 40 min, a SAC cell (1 update/step) about 4 min; one 1000-step walker episode about 0.6 s (measured
#: with the 2x256 policy on a loaded core), 10 nominal + 10 x 5 training-curve episodes per training cell.
PRESET_ESTIMATES: dict[str, str] = {
    "default": (
        "about 50 min on 2 cores (estimate: 2x40 min SACWithModel + 4 min SAC training, in parallel about "
        "44 min; 1200 evaluation episodes of ~0.6 s, about 6 min on 2 workers)"
    ),
    "study": (
        "about 5 h on 2 cores (estimate: 12 SACWithModel cells x 40 min + 3 SAC cells x 4 min = 8.2 h of "
        "training on one core, 6000 evaluation episodes ~1 h, 15 x 60 training-time episodes ~10 min: "
        "~9.4 core-hours on 2 workers; assumes l2/fdiv train as fast as nll)"
    ),
    "dr": (
        "about 5 h on 2 cores (estimate: 12 SACWithModel cells x 40 min + 6 SAC cells x 4 min = 8.4 h of "
        "training on one core -- the DR resets add ~20 x 2 ms per run --, 7200 evaluation episodes ~1.2 h, "
        "18 x 60 training-time episodes ~11 min: ~9.8 core-hours on 2 workers; about half, ~2.5 h, when the "
        "sac/nll/uduc cells of a finished study are copied into the folder first: they are reused)"
    ),
}


def _hyperparams_of(values: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The ``hyperparams`` mapping of a preset / config file / override, checked and converted."""
    from sb3_uduc.hyperparams import validate_hyperparams

    raw = values.get("hyperparams") or {}
    if not isinstance(raw, Mapping):
        raise ValueError(f"{where}: hyperparams must be a mapping of hyperparameters, got {raw!r}")
    return validate_hyperparams(raw, where=where)


def _load_preset(name: str) -> dict[str, Any]:
    if name in PRESETS:
        return dict(PRESETS[name])
    path = Path(name)
    if path.suffix in (".yml", ".yaml") and path.is_file():
        import yaml

        data = yaml.safe_load(path.read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a sweep config must be a mapping of SweepConfig fields")
        base_name = data.pop("base", "default")
        if base_name not in PRESETS:
            raise UnknownPresetError(
                f"{path}: unknown base preset {base_name!r}; valid presets: {', '.join(PRESETS)}"
            )
        base = dict(PRESETS[base_name])
        if "hyperparams" in data:  # merged into the base preset's, like explicit overrides
            data["hyperparams"] = {
                **base.get("hyperparams", {}),
                **_hyperparams_of(data, f"sweep config {path}"),
            }
        base.update(data)
        return base
    raise UnknownPresetError(
        f"unknown sweep config {name!r}; valid configs: {', '.join(PRESETS)} (or a path to a .yml file)"
    )


def make_config(preset: str = "default", **overrides: Any) -> SweepConfig:
    """Build and validate a sweep configuration from a preset plus explicit settings.

    :param preset: a :data:`PRESETS` name or a YAML file of :class:`SweepConfig` fields (optionally
        ``base: <preset>``)
    :param overrides: :class:`SweepConfig` fields; ``None`` values are ignored (= keep the preset's: pass
        ``"none"`` to switch ``nominal_threshold`` / ``alt_quantile`` off); ``hyperparams`` are merged into the
        preset's (a key given here replaces the preset's value)
    :return: the validated configuration (``nominal_threshold`` and ``alt_quantile`` resolved to a number or
        ``None``)
    :raises UnknownPresetError: unknown preset
    :raises ValueError: unknown task/parameter (:class:`sb3_uduc.envs.EnvSpecError`), bad counts, hyperparameters
        that no algorithm of the sweep takes or invalid values
        (:class:`~sb3_uduc.hyperparams.HyperparameterError`), ``hyperparams`` together with ``model_path``
    :raises sb3_uduc.evaluation.algorithms.UnknownAlgorithmError: unknown algorithm
    """
    values = _load_preset(preset)
    given = {k: v for k, v in overrides.items() if v is not None}
    explicit: dict[str, Any] = {}
    if "hyperparams" in values:
        values["hyperparams"] = _hyperparams_of(values, f"sweep config {preset!r}")
    if "hyperparams" in given:
        if given.get("model_path") or values.get("model_path"):
            raise ValueError(
                "hyperparams are for training; --model evaluates a saved model as it is (drop --hyperparams)"
            )
        explicit = _hyperparams_of(given, "hyperparams override")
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
    task = _training_task(cfg)
    params = tuple(task.param(p).name for p in cfg.params) if cfg.params else ()
    algos = cfg.algos if cfg.model_path else tuple(validate_algorithms(cfg.algos))
    if cfg.episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {cfg.episodes}")
    if cfg.grid_points < 2:
        raise ValueError(f"grid_points must be >= 2 (Robust-AUC needs two values), got {cfg.grid_points}")
    if not cfg.seeds and not cfg.model_path:
        raise ValueError("at least one seed is needed")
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


def _training_task(cfg: SweepConfig) -> TaskSpec:
    if cfg.env_id:
        return parse_env_id(cfg.env_id)[0]
    try:
        return get_task(cfg.task)
    except ValueError:
        return parse_env_id(cfg.task)[0]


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

    :param config: a configuration from :func:`make_config`
    :return: the plan
    """
    task = _training_task(config)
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
    :func:`_check_folder` for how a folder without DR cells accepts them.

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


def _check_folder(out: Path, plan: SweepPlan, store: CellStore) -> None:
    """Refuse a folder whose cells were computed with other settings; then record this sweep's in ``sweep.json``.

    The DR ranges only shape the training cells of the DR algorithms: a folder with no such cell accepts any
    ranges (e.g. a folder holding a study's nominal cells, which a ``dr`` sweep then reuses), and a sweep
    without DR algorithms keeps the folder's recorded ranges.
    """
    meta_path = out / "sweep.json"
    fp = sweep_fingerprint(plan)
    if meta_path.exists():
        old = json.loads(meta_path.read_text()).get("fingerprint", {})
        if "dr_ranges" in old and "dr_ranges" not in fp:
            fp["dr_ranges"] = old["dr_ranges"]  # no DR cell runs now: keep the folder's ranges on record
        elif old.get("dr_ranges") != fp.get("dr_ranges") and not any(
            row.get("randomize") for row in store.of_kind("train")
        ):
            old = {**old, "dr_ranges": fp.get("dr_ranges")}  # no DR cell computed yet: nothing to mismatch
        diff = sorted(k for k in set(old) | set(fp) if old.get(k) != fp.get(k))
        if diff:
            details = "; ".join(f"{k}: folder has {old.get(k)!r}, now {fp.get(k)!r}" for k in diff)
            raise SweepMismatchError(
                f"{out} holds a sweep with different settings ({details}); "
                "use a new --out folder, or the same settings to resume"
            )
    for key, payload in plan.train.items():
        row = store.rows.get(key)
        if row is None:
            continue
        if row["kwargs"] != payload["kwargs"] or row["timesteps"] != payload["timesteps"]:
            raise SweepMismatchError(
                f"{out}: training cell {key} was trained with other hyperparameters "
                f"(timesteps {row['timesteps']} vs {payload['timesteps']}; kwargs {row['kwargs']} vs "
                f"{payload['kwargs']}); the zoo config changed? Use a new --out folder"
            )
        if row.get("randomize") != payload.get("randomize"):
            raise SweepMismatchError(
                f"{out}: training cell {key} was trained with other DR ranges (folder: "
                f"{row.get('randomize')}, now: {payload.get('randomize')}); use a new --out folder"
            )
        if not (out / row["model"]).is_file():
            raise SweepMismatchError(
                f"{out}: training cell {key} is recorded as finished but {row['model']} is missing; "
                "restore it or delete its line from cells.jsonl"
            )
    meta = {"fingerprint": fp, "config": plan.config.to_dict(), "hyperparams": effective_hyperparams(plan)}
    atomic_write_text(meta_path, json.dumps(meta, indent=2, sort_keys=True) + "\n")


class SweepLockedError(RuntimeError):
    """Another sweep process is running in the same results folder."""


@contextlib.contextmanager
def _folder_lock(out: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``out/.lock`` (released by the OS if the process dies)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no protection against two drivers
        yield
        return
    with open(out / ".lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepLockedError(
                f"another sweep is running in {out}; wait for it or use another --out"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    :param out: results folder
    :param summary: summary rows (``summary.csv``)
    :param auc: Robust-AUC rows (``robust_auc.csv``)
    :param labels: algorithm -> legend label
    :param params: perturbed parameters
    :param n_cells: cells of the sweep
    :param n_done: cells finished (before and during this run)
    :param n_ran: cells run in this call
    :param failed: ``(cell key, error message)`` of cells that raised (rerun to retry)
    :param interrupted: stopped early (``max_cells`` or Ctrl-C)
    :param wall_s: duration of this call
    :param report: every table of the sweep (:class:`sb3_uduc.evaluation.report.Report`)
    """

    out: Path
    summary: list[dict[str, Any]]
    auc: list[dict[str, Any]]
    labels: dict[str, str]
    params: list[str]
    n_cells: int
    n_done: int
    n_ran: int
    failed: list[tuple[str, str]]
    interrupted: bool
    wall_s: float
    report: Report | None = None

    @property
    def complete(self) -> bool:
        """Whether every cell of the sweep has finished."""
        return self.n_done == self.n_cells


def plan_report(plan: SweepPlan, store: CellStore) -> Report:
    """Every table of a sweep, from the finished cells of its plan.

    Only the cells of ``plan`` are used (a folder may hold more, from a larger earlier sweep).

    :param plan: the sweep plan
    :param store: the finished cells
    :return: the report
    """
    keys = sorted(plan.train) + sorted(plan.evals)
    return compute_report([store.rows[k] for k in keys if k in store], context_from_plan(plan))


def write_outputs(
    plan: SweepPlan, store: CellStore, out: Path
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Write every table and figure (:func:`sb3_uduc.evaluation.report.write_report`) of the finished cells.

    :param plan: the sweep plan
    :param store: the finished cells
    :param out: results folder
    :return: ``(summary rows, robust-AUC rows)``
    """
    report = plan_report(plan, store)
    write_report(report, out)
    return report.summary, report.auc


def _train_line(key: str, row: Mapping[str, Any]) -> str:
    """The console line of a finished training cell (time, evaluation time, nominal return)."""
    import numpy as np

    last = row.get("last_train_reward")
    parts = [f"last training episode reward {'-' if last is None else format(last, '.1f')}"]
    if row.get("nominal_rewards"):
        parts.append(f"nominal median return {float(np.median(row['nominal_rewards'])):.1f}")
    if row.get("eval_s"):
        parts.append(f"{row['eval_s']:.0f} s of it evaluating")
    return f"trained {key} in {row['wall_s']:.0f} s ({'; '.join(parts)})"


def run_sweep(
    config: SweepConfig,
    out: str | Path,
    backend: str = "local",
    workers: int = 2,
    ray_address: str | None = None,
    max_cells: int | None = None,
    progress: bool = True,
    console: Any = None,
) -> SweepResult:
    """Run (or resume) a sweep into ``out``.

    :param config: the configuration (:func:`make_config`)
    :param out: results folder (created; reuse it to resume)
    :param backend: ``"local"`` (spawn process pool), ``"ray"`` or ``"serial"`` (in-process)
    :param workers: cells run at the same time (local pool size / local Ray CPUs)
    :param ray_address: address of an existing Ray cluster (``ray`` backend)
    :param max_cells: stop after this many cells have finished in this call (resume drills, tests)
    :param progress: show a rich progress display
    :param console: a :class:`rich.console.Console` (default: a new one)
    :return: what happened; the tables are also in ``out``; ``out/sweep.json`` records the settings and the
        effective hyperparameters of every algorithm
    :raises sb3_uduc.evaluation.algorithms.ModelEnvMismatchError: a user model (``model_path``) whose spaces
        are not the environment's
    """
    from rich.console import Console

    start = time.perf_counter()
    console = console or Console()
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    plan = make_plan(config)
    if config.model_path:  # once, up front (not once per evaluation cell)
        check_model_env(config.model_path, plan.nominal_env_id)
    with _folder_lock(out):
        for stale in out.glob("models/.*.tmp"):  # a model write cut by a kill
            stale.unlink()
        return _run_locked(plan, out, backend, workers, ray_address, max_cells, progress, console, start)


def _run_locked(
    plan: SweepPlan,
    out: Path,
    backend: str,
    workers: int,
    ray_address: str | None,
    max_cells: int | None,
    progress: bool,
    console: Any,
    start: float,
) -> SweepResult:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    config = plan.config
    store = CellStore(out / "cells.jsonl")
    if store.repaired:
        console.print(f"[yellow]{out / 'cells.jsonl'}: dropped a torn last line (interrupted write)[/yellow]")
    _check_folder(out, plan, store)

    todo_train = [k for k in plan.train if k not in store]
    todo_eval = [k for k in plan.evals if k not in store]
    n_cells = len(plan.train) + len(plan.evals)
    failed: list[tuple[str, str]] = []
    interrupted = False
    n_ran = 0
    if todo_train or todo_eval:
        engine = make_backend(backend, workers, ray_address)
        capacity = engine.capacity
        handles: dict[tuple[str, int], Any] = {}  # (algo, seed) -> model handle for remote workers

        def model_source(algo: str, seed: int, rel: str) -> tuple[str, Any]:
            """Absolute model path + cache key, and the handle for remote backends."""
            if algo == USER_MODEL:
                path = Path(rel)
                key = plan_fp.get("model_sha256", str(path))
            else:
                path = out / rel
                key = store.rows[f"train/{algo}/{seed}"].get("model_sha256", str(path))
            if engine.return_bytes and (algo, seed) not in handles:
                handles[(algo, seed)] = engine.put_model(path.read_bytes())
            return str(path), (key, handles.get((algo, seed)))

        plan_fp = sweep_fingerprint(plan) if config.model_path else {}

        def submit_eval(key: str) -> None:
            payload = dict(plan.evals[key])
            path, (mkey, handle) = model_source(payload["algo"], payload["seed"], payload["model_relpath"])
            payload.update(model_path=path, model_key=mkey)
            engine.submit(key, payload, handle)

        def train_done(algo: str, seed: int) -> bool:
            return algo == USER_MODEL or f"train/{algo}/{seed}" in store

        blocked: list[str] = []
        progress_ctx = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            disable=not progress,
            transient=False,
        )
        try:
            with progress_ctx as bar:
                bar_train = bar.add_task(
                    "training cells", total=len(plan.train), completed=len(plan.train) - len(todo_train)
                )
                bar_eval = bar.add_task(
                    "evaluation cells", total=len(plan.evals), completed=len(plan.evals) - len(todo_eval)
                )
                # Seed-major training order, so that a sweep stopped early holds whole seeds of every algorithm.
                order = {k: i for i, k in enumerate(plan.train)}
                queue_train = sorted(todo_train, key=lambda k: (plan.train[k]["seed"], order[k]))
                queue_eval: list[str] = []
                for key in todo_eval:
                    p = plan.evals[key]
                    (queue_eval if train_done(p["algo"], p["seed"]) else blocked).append(key)

                def fill() -> None:
                    # At most `capacity` cells in flight, a ready evaluation before the next training cell:
                    # a finished model is evaluated at once, so an interrupted sweep keeps complete cells.
                    while (queue_eval or queue_train) and (capacity is None or engine.pending() < capacity):
                        if queue_eval:
                            submit_eval(queue_eval.pop(0))
                            continue
                        key = queue_train.pop(0)
                        payload = dict(plan.train[key])
                        payload.update(
                            model_path=str(out / payload["model_relpath"]), return_bytes=engine.return_bytes
                        )
                        engine.submit(key, payload)

                fill()
                while engine.pending():
                    for key, row, error in engine.wait():
                        if error is not None or row is None:
                            failed.append((key, f"{type(error).__name__}: {error}"))
                            console.print(f"[red]cell {key} failed: {type(error).__name__}: {error}[/red]")
                            continue
                        if row["kind"] == "train":
                            data = row.pop("model_bytes", None)
                            if data is not None:
                                atomic_write_bytes(out / row["model"], data)
                                handles[(row["algo"], row["seed"])] = engine.put_model(data)
                            store.append(row)
                            bar.advance(bar_train)
                            console.print(_train_line(key, row))
                            ready = [
                                k
                                for k in blocked
                                if plan.evals[k]["algo"] == row["algo"]
                                and plan.evals[k]["seed"] == row["seed"]
                            ]
                            blocked = [k for k in blocked if k not in ready]
                            queue_eval.extend(ready)
                        else:
                            store.append(row)
                            bar.advance(bar_eval)
                        n_ran += 1
                        if max_cells is not None and n_ran >= max_cells:
                            interrupted = True
                            break
                    if interrupted:
                        break
                    fill()
        except KeyboardInterrupt:
            interrupted = True
            console.print(f"[yellow]interrupted: rerun with --out {out} to resume[/yellow]")
        finally:
            engine.shutdown(cancel=interrupted)
        for key in blocked:
            if not interrupted:
                failed.append((key, "its training cell failed"))
    report = plan_report(plan, store)
    write_report(report, out)
    n_done = sum(1 for k in (*plan.train, *plan.evals) if k in store)
    return SweepResult(
        out=out,
        summary=report.summary,
        auc=report.auc,
        labels=plan.labels,
        params=plan.params,
        n_cells=n_cells,
        n_done=n_done,
        n_ran=n_ran,
        failed=failed,
        interrupted=interrupted,
        wall_s=time.perf_counter() - start,
        report=report,
    )
