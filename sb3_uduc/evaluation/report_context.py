"""What the report of a sweep is computed with (:class:`ReportContext`) besides the cell rows.

The context holds the task, the expected grid, labels and orders, and the report settings: the nominal
threshold (:func:`resolve_threshold`, default per task: :data:`NOMINAL_THRESHOLDS`), the alternative
quantile (:func:`resolve_alt_quantile`), the bootstrap of the paired differences, their baseline (MBPO on
each algorithm's learner, :func:`paired_baseline`: ``uduc - nll``, ``td3-uduc - td3-nll``) and the further
pairs (:data:`EXTRA_PAIRS`: UDUC against L2 and FDIV, and the domain-randomization comparison). It comes from a sweep plan
(:func:`context_from_plan`: what :func:`~sb3_uduc.evaluation.sweep.run_sweep` writes) or from the rows alone
and the settings a results folder recorded (:func:`context_from_rows`: ``--report-only``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_uduc.envs import TaskSpec, canonical_value, get_task, parse_env_id

__all__ = [
    "BASELINE",
    "EXTRA_PAIRS",
    "NOMINAL_THRESHOLDS",
    "USER_MODEL",
    "ReportContext",
    "context_from_plan",
    "context_from_rows",
    "default_threshold",
    "paired_baseline",
    "resolve_alt_quantile",
    "resolve_threshold",
    "sort_algos",
    "task_grid",
]


#: name of the pseudo-algorithm of a user-supplied model (``--model``; :mod:`sb3_uduc.evaluation.plan` re-exports it)
USER_MODEL = "model"

#: Default ``nominal_threshold`` per training task (base name): a cell whose nominal median return is below
#: it "did not learn the nominal task". 600 of 1000 on walker_stand = the walker stands. Other tasks: none.
NOMINAL_THRESHOLDS: dict[str, float] = {"WalkerStand": 600.0}

#: The algorithm the paired differences subtract (MBPO, the ``nll`` ensemble loss): ``uduc - nll``; an
#: algorithm of another learner subtracts that learner's variant of it (``td3-uduc - td3-nll``, see
#: :func:`paired_baseline`).
BASELINE = "nll"

#: Further paired differences ``(algo, baseline)``, reported when the sweep has both. Does UDUC beat the
#: other regularized losses (``uduc - l2``, ``uduc - fdiv``: the paper's Fig. 5 compares all four)? And the
#: questions of the domain-randomization comparison: does UDUC+DR beat DR (``uduc-dr - nll-dr``: the same
#: learner and training distribution, only the model loss differs; ``uduc-dr - sac-dr``)? Does UDUC trained on
#: one environment match DR (``uduc - nll-dr``, ``uduc - sac-dr``)? What does DR do for each learner
#: (``sac-dr - sac``, ``uduc-dr - uduc``)? (``* - nll`` are in the main table: the DR algorithms are SAC-based,
#: so ``uduc-dr - nll``, ``nll-dr - nll``, ``sac-dr - nll``.)
EXTRA_PAIRS: tuple[tuple[str, str], ...] = (
    ("uduc", "l2"),
    ("uduc", "fdiv"),
    ("uduc-dr", "nll-dr"),
    ("uduc-dr", "sac-dr"),
    ("uduc", "nll-dr"),
    ("uduc", "sac-dr"),
    ("sac-dr", "sac"),
    ("uduc-dr", "uduc"),
)

_OFF = ("none", "off", "null")


def paired_baseline(algo: str, baseline: str = BASELINE) -> str:
    """The algorithm the main paired difference of ``algo`` subtracts: ``baseline`` on the same learner.

    The SAC-based algorithms (``l2``, ``uduc``, ``sac``, ``sac-utd``, the DR ones ``nll-dr``, ``uduc-dr``,
    ``sac-dr``) and names outside the registry (a user model) subtract ``baseline`` itself (``uduc - nll``);
    an algorithm of another learner (:attr:`~sb3_uduc.evaluation.algorithms.AlgorithmSpec.learner`) subtracts
    that learner's variant ``<learner>-<baseline>`` when it is registered (``td3-uduc - td3-nll``,
    ``tqc-fdiv - tqc-nll``, the model-free ``crossq - crossq-nll``), else ``baseline``.

    :param algo: algorithm name
    :param baseline: the baseline of the SAC-based algorithms (:data:`BASELINE`)
    :return: the algorithm subtracted (``algo`` itself for a baseline: no difference)
    """
    from sb3_uduc.evaluation.algorithms import ALGORITHMS

    spec = ALGORITHMS.get(algo)
    if spec is None or spec.learner == "sac":
        return baseline
    own = f"{spec.learner}-{baseline}"
    return own if own in ALGORITHMS else baseline


def default_threshold(task: str | TaskSpec) -> float | None:
    """The default ``nominal_threshold`` of a training task.

    :param task: task name, alias, base ID or spec
    :return: :data:`NOMINAL_THRESHOLDS`'s value, or ``None`` (no flag) for a task without one
    """
    return NOMINAL_THRESHOLDS.get(get_task(task).name)


def resolve_threshold(value: float | str | None, task: str | TaskSpec) -> float | None:
    """A ``nominal_threshold`` setting as a number or ``None``.

    :param value: a number (``>= 0``), ``"auto"`` (the task's default, :func:`default_threshold`), or
        ``None`` / ``"none"`` / ``"off"`` (no threshold: nothing is flagged)
    :param task: the training task
    :return: the threshold or ``None``
    :raises ValueError: for anything else
    """
    if value is None or (isinstance(value, str) and value.lower() in _OFF):
        return None
    if isinstance(value, str) and value.lower() == "auto":
        return default_threshold(task)
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if isinstance(value, bool) or not math.isfinite(number) or number < 0:
        raise ValueError(
            f"nominal_threshold must be a return >= 0, 'auto' (the task's default: {NOMINAL_THRESHOLDS}) or "
            f"'none', got {value!r}"
        )
    return number


def resolve_alt_quantile(value: float | str | None) -> float | None:
    """An ``alt_quantile`` setting as a number or ``None``.

    :param value: a quantile in ``(0, 1)`` (e.g. 0.1), or ``None`` / ``"none"`` / ``"off"``
    :return: the quantile or ``None``
    :raises ValueError: for anything else
    """
    if value is None or (isinstance(value, str) and value.lower() in _OFF):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if isinstance(value, bool) or not 0.0 < number < 1.0:
        raise ValueError(f"alt_quantile must be a quantile in (0, 1) such as 0.1, or 'none', got {value!r}")
    return number


def sort_algos(algos: Iterable[str]) -> list[str]:
    """Algorithms in registry order (the paper's: nll, l2, fdiv, uduc, then sac, sac-utd); others after, sorted.

    :param algos: algorithm names
    :return: the sorted, de-duplicated names
    """
    from sb3_uduc.evaluation.algorithms import ALGORITHMS

    order = {name: i for i, name in enumerate(ALGORITHMS)}
    return sorted(set(algos), key=lambda a: (order.get(a, len(order)), a))


def task_grid(
    task: TaskSpec, params: Sequence[str], grid_points: int, range_convention: str = "paper"
) -> dict[str, list[float]]:
    """The tested values per parameter: ``linspace`` over Table 1's range, canonical as in the env IDs.

    :param task: the training task
    :param params: parameters (full names); empty = all of the task's
    :param grid_points: values per parameter
    :param range_convention: ``"paper"`` or ``"rwrl"``
    :return: parameter -> sorted values, in the task's parameter order
    """
    chosen = [p for p in task.params if p in params] if params else list(task.params)
    return {
        name: sorted(
            {
                canonical_value(float(v))
                for v in task.params[name].test_grid(n=grid_points, convention=range_convention)
            }
        )
        for name in chosen
    }


@dataclass
class ReportContext:
    """What the tables and figures need besides the rows.

    :param task: the training task
    :param nominal: parameter -> nominal (training) value (the dashed lines)
    :param grid: parameter -> expected values (``None``: the values the rows have)
    :param labels: algorithm -> label
    :param algos: algorithm order
    :param params: parameter order
    :param threshold: ``nominal_threshold`` (``None``: nothing flagged)
    :param alt_quantile: quantile of the alternative Robust-AUC (``None``: not computed)
    :param n_resamples: bootstrap resamples of the paired differences
    :param bootstrap_seed: bootstrap seed
    :param baseline: the algorithm the paired differences of the SAC-based algorithms subtract; those of
        another learner subtract its variant (:meth:`baseline_of`)
    :param pairs: further ``(algo, baseline)`` differences, computed when both are in the rows
    :param dr_ranges: the DR training ranges of the ``*-dr`` algorithms (``None``: no such algorithm)
    """

    task: TaskSpec
    nominal: dict[str, float]
    grid: dict[str, list[float]] | None
    labels: dict[str, str]
    algos: list[str]
    params: list[str]
    threshold: float | None = None
    alt_quantile: float | None = None
    n_resamples: int = 10_000
    bootstrap_seed: int = 0
    baseline: str = BASELINE
    pairs: tuple[tuple[str, str], ...] = EXTRA_PAIRS
    dr_ranges: dict[str, list[Any]] | None = None

    @property
    def headers(self) -> dict[str, str]:
        """Parameter -> short column title (``thigh``, ``damping``, ...)."""
        return {p: self.task.params[p].short if p in self.task.params else p for p in self.params}

    def baseline_of(self, algo: str) -> str:
        """The algorithm the main paired difference of ``algo`` subtracts (:func:`paired_baseline`).

        :param algo: algorithm name
        :return: :attr:`baseline` on the learner of ``algo`` (``nll``, ``td3-nll``, ...)
        """
        return paired_baseline(algo, self.baseline)


def context_from_plan(plan: Any) -> ReportContext:
    """The report context of a sweep plan (what :func:`~sb3_uduc.evaluation.sweep.run_sweep` writes).

    :param plan: a :class:`sb3_uduc.evaluation.plan.SweepPlan`
    :return: the context
    """
    cfg = plan.config
    return ReportContext(
        task=plan.task,
        nominal={p: plan.nominal[p] for p in plan.params},
        grid={p: list(v) for p, v in plan.grid.items()},
        labels=dict(plan.labels),
        algos=sort_algos(plan.algos),
        params=list(plan.params),
        threshold=resolve_threshold(cfg.nominal_threshold, plan.task),
        alt_quantile=resolve_alt_quantile(cfg.alt_quantile),
        n_resamples=int(cfg.bootstrap_resamples),
        bootstrap_seed=int(cfg.bootstrap_seed),
        dr_ranges=plan.dr_ranges,
    )


def context_from_rows(
    rows: Sequence[Mapping[str, Any]],
    threshold: float | str | None = "auto",
    alt_quantile: float | str | None = None,
    settings: Mapping[str, Any] | None = None,
) -> ReportContext:
    """The report context derived from cell rows (and, optionally, a sweep's recorded settings).

    :param rows: the cell rows (``cells.jsonl``)
    :param threshold: ``nominal_threshold`` (see :func:`resolve_threshold`); ``"auto"``: the settings' value
        when given, else the task's default
    :param alt_quantile: ``alt_quantile`` (see :func:`resolve_alt_quantile`); ``"auto"``: the settings' value
        when given, else none
    :param settings: the ``config`` of a ``sweep.json`` (the expected grid, the report settings and the label
        of a user model come from it); ``None``: derive everything from the rows
    :return: the context
    :raises ValueError: without rows, or with rows of more than one task
    """
    from sb3_uduc.evaluation.algorithms import ALGORITHMS

    if not rows:
        raise ValueError("no cell rows: nothing to report")
    tasks = {parse_env_id(str(r["env_id"]))[0].name for r in rows}
    if len(tasks) != 1:
        raise ValueError(
            f"cell rows of several tasks ({', '.join(sorted(tasks))}); report one sweep at a time"
        )
    task = get_task(tasks.pop())
    settings = dict(settings or {})
    train_env = next((str(r["env_id"]) for r in rows if r["kind"] == "train"), settings.get("env_id"))
    base = parse_env_id(train_env)[1] if train_env else {}
    seen = list(dict.fromkeys(str(r["param"]) for r in rows if r["kind"] == "eval"))
    params = [p for p in task.params if p in seen]
    grid: dict[str, list[float]] | None = None
    if "grid_points" in settings:
        grid = task_grid(
            task, params, int(settings["grid_points"]), str(settings.get("range_convention", "paper"))
        )
    else:
        values: dict[str, set[float]] = {p: set() for p in params}
        for r in rows:
            if r["kind"] == "eval":
                values[str(r["param"])].add(float(r["value"]))
        grid = {p: sorted(v) for p, v in values.items()}
    algos = sort_algos(str(r["algo"]) for r in rows)
    labels = {a: ALGORITHMS[a].label if a in ALGORITHMS else a for a in algos}
    if USER_MODEL in labels and settings.get("model_path"):
        labels[USER_MODEL] = Path(str(settings["model_path"])).stem
    dr_rows = [r["randomize"] for r in rows if r["kind"] == "train" and r.get("randomize")]
    dr_ranges = {p: list(dr_rows[0][p]) for p in task.params if p in dr_rows[0]} if dr_rows else None
    if threshold == "auto":
        threshold = settings.get("nominal_threshold", "auto")
    if alt_quantile == "auto":
        alt_quantile = settings.get("alt_quantile")
    return ReportContext(
        task=task,
        nominal={p: float(base.get(p, task.params[p].nominal)) for p in params},
        grid=grid,
        labels=labels,
        algos=algos,
        params=params,
        threshold=resolve_threshold(threshold, task),
        alt_quantile=resolve_alt_quantile(alt_quantile),
        n_resamples=int(settings.get("bootstrap_resamples", 10_000)),
        bootstrap_seed=int(settings.get("bootstrap_seed", 0)),
        dr_ranges=dr_ranges,
    )
