"""Every table and figure of a sweep, computed from its cell rows alone (``cells.jsonl``).

:func:`run_sweep <sb3_uduc.evaluation.sweep.run_sweep>` ends with :func:`write_report` on the cells of its
plan; :func:`report_folder` (``python -m sb3_uduc eval --report-only --out FOLDER``) recomputes the same files
from a results folder's ``cells.jsonl`` -- with the report settings of its ``sweep.json`` when there is one
(nominal threshold, alternative quantile, bootstrap, expected grid), else the defaults of the task -- so that
published numbers can be checked against the committed rows.

Files written into the results folder:

* ``summary.csv`` -- per ``(algo, param, value)``: median / quartiles / mean of the pooled episodes;
* ``robust_auc.csv`` -- per ``(algo, param)``: **the headline** ``robust_auc`` (Robust-AUC of the pooled
  median curve, as plotted), its spread over seeds (``seed_*``: per-seed Robust-AUC), the algorithm's nominal
  return and how many of its seeds are below the nominal threshold; with ``alt_quantile`` also
  ``robust_auc_alt`` (the Robust-AUC of that quantile curve of the pooled episodes);
* ``robust_auc_seeds.csv`` -- the per-seed Robust-AUC;
* ``paired.csv`` -- per ``(algo, param)``: the paired per-seed difference to MBPO (``algo - nll``), its mean
  and a seeded percentile-bootstrap interval over seeds; with domain-randomization learners also the pairs of
  :data:`EXTRA_PAIRS` that the sweep has (``uduc-dr - nll-dr``, ``uduc - sac-dr``, ...; column
  ``baseline``);
* ``nominal.csv`` -- per training cell: nominal return (``nominal_episodes`` deterministic episodes on the
  training env after training) and whether it is below the threshold;
* ``training_curves.csv`` / ``training_curves.png`` -- when the training cells recorded curves
  (``train_eval_freq > 0``): return vs env steps, median and IQR over seeds (the paper's Fig. 4);
* ``curves.png`` -- testing curves (the paper's Fig. 5: median and 25-75% band, dashed nominal line,
  Robust-AUC in the legend, algorithms that did not learn the nominal task drawn dotted / dashed);
* ``robust_auc.md`` -- the Robust-AUC and paired-difference tables in Markdown, with their footnotes (and
  the DR training ranges when the sweep has DR learners; ``curves.png`` shades them).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_uduc.envs import TaskSpec, canonical_value, get_task, parse_env_id
from sb3_uduc.evaluation.aggregate import (
    ALT_AUC_FIELDS,
    AUC_FIELDS,
    CURVE_FIELDS,
    NOMINAL_FIELDS,
    PAIRED_FIELDS,
    SEED_AUC_FIELDS,
    SUMMARY_FIELDS,
    atomic_write_text,
    format_csv,
    nominal_by_algo,
    nominal_table,
    paired_differences,
    robust_auc_table,
    seed_auc_table,
    summarize,
    training_curve_table,
)

__all__ = [
    "BASELINE",
    "EXTRA_PAIRS",
    "NOMINAL_THRESHOLDS",
    "Report",
    "ReportContext",
    "compute_report",
    "context_from_plan",
    "context_from_rows",
    "default_threshold",
    "markdown_report",
    "paired_rich_table",
    "print_report",
    "report_folder",
    "resolve_alt_quantile",
    "resolve_threshold",
    "robust_auc_rich_table",
    "sort_algos",
    "task_grid",
    "write_report",
]

#: Default ``nominal_threshold`` per training task (base name): a cell whose nominal median return is below
#: it "did not learn the nominal task". 600 of 1000 on walker_stand = the walker stands. Other tasks: none.
NOMINAL_THRESHOLDS: dict[str, float] = {"WalkerStand": 600.0}

#: The algorithm the paired differences subtract (MBPO).
BASELINE = "nll"

#: Further paired differences ``(algo, baseline)``, reported when the sweep has both: the questions of the
#: domain-randomization comparison. Does UDUC+DR beat DR (``uduc-dr - nll-dr``: the same learner and
#: training distribution, only the model loss differs; ``uduc-dr - sac-dr``)? Does UDUC trained on one
#: environment match DR (``uduc - nll-dr``, ``uduc - sac-dr``)? (``* - nll`` are in the main table.)
EXTRA_PAIRS: tuple[tuple[str, str], ...] = (
    ("uduc-dr", "nll-dr"),
    ("uduc-dr", "sac-dr"),
    ("uduc", "nll-dr"),
    ("uduc", "sac-dr"),
)

_OFF = ("none", "off", "null")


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
    :param baseline: the algorithm the paired differences subtract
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


def context_from_plan(plan: Any) -> ReportContext:
    """The report context of a sweep plan (what :func:`run_sweep` writes).

    :param plan: a :class:`sb3_uduc.evaluation.sweep.SweepPlan`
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
    from sb3_uduc.evaluation.sweep import USER_MODEL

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


@dataclass
class Report:
    """The tables of a sweep (see the module docstring for their columns).

    :param context: what they were computed with
    :param summary: per ``(algo, param, value)``
    :param auc: per ``(algo, param)``
    :param seed_auc: per ``(algo, param, seed)``
    :param paired: per ``(algo, param)``, against :attr:`ReportContext.baseline`, then per ``(algo, baseline,
        param)`` of :attr:`ReportContext.pairs`
    :param nominal: per training cell
    :param nominal_algo: per algorithm
    :param curves: training curves per ``(algo, env steps)``
    """

    context: ReportContext
    summary: list[dict[str, Any]] = field(default_factory=list)
    auc: list[dict[str, Any]] = field(default_factory=list)
    seed_auc: list[dict[str, Any]] = field(default_factory=list)
    paired: list[dict[str, Any]] = field(default_factory=list)
    nominal: list[dict[str, Any]] = field(default_factory=list)
    nominal_algo: dict[str, dict[str, Any]] = field(default_factory=dict)
    curves: list[dict[str, Any]] = field(default_factory=list)


def compute_report(rows: Iterable[Mapping[str, Any]], context: ReportContext) -> Report:
    """All tables from cell rows.

    :param rows: training and evaluation rows
    :param context: the report context
    :return: the report
    """
    rows = list(rows)
    evals = [r for r in rows if r["kind"] == "eval"]
    trains = sorted((r for r in rows if r["kind"] == "train"), key=lambda r: (r["algo"], int(r["seed"])))
    c = context
    nominal = nominal_table(trains, c.threshold, c.algos)
    by_algo = nominal_by_algo(nominal)
    max_reward = c.task.max_episode_reward
    seed_auc = seed_auc_table(evals, max_reward, c.grid, c.algos, c.params)
    paired = paired_differences(
        seed_auc, c.baseline, c.n_resamples, c.bootstrap_seed, algo_order=c.algos, param_order=c.params
    )
    for algo, baseline in c.pairs:
        if baseline != c.baseline:  # (x, nll) is in the main table already
            paired += paired_differences(
                seed_auc, baseline, c.n_resamples, c.bootstrap_seed, param_order=c.params, algos=[algo]
            )
    return Report(
        context=c,
        summary=summarize(evals, c.algos, c.params),
        auc=robust_auc_table(evals, max_reward, c.grid, c.algos, c.params, c.alt_quantile, by_algo),
        seed_auc=seed_auc,
        paired=paired,
        nominal=nominal,
        nominal_algo=by_algo,
        curves=training_curve_table(trains, c.algos),
    )


def write_report(report: Report, out: str | Path) -> list[Path]:
    """Write every table and figure of a report into a folder (deterministic bytes: reruns give equal files).

    :param report: the report
    :param out: the results folder
    :return: the written files
    """
    from sb3_uduc.evaluation.plots import plot_testing_curves, plot_training_curves

    out = Path(out)
    c = report.context
    auc_fields = AUC_FIELDS + (ALT_AUC_FIELDS if c.alt_quantile is not None else ())
    texts = {
        "summary.csv": format_csv(report.summary, SUMMARY_FIELDS),
        "robust_auc.csv": format_csv(report.auc, auc_fields),
        "robust_auc_seeds.csv": format_csv(report.seed_auc, SEED_AUC_FIELDS),
        "paired.csv": format_csv(report.paired, PAIRED_FIELDS),
        "nominal.csv": format_csv(report.nominal, NOMINAL_FIELDS),
        "robust_auc.md": markdown_report(report),
    }
    if report.curves:
        texts["training_curves.csv"] = format_csv(report.curves, CURVE_FIELDS)
    written = []
    for name, text in texts.items():
        atomic_write_text(out / name, text)
        written.append(out / name)
    if report.summary:
        written.append(
            plot_testing_curves(
                report.summary,
                report.auc,
                out / "curves.png",
                nominal=c.nominal,
                labels=c.labels,
                title=f"{c.task.name}: testing curves (median, 25-75%)",
                max_reward=c.task.max_episode_reward,
                param_order=c.params,
                algo_order=c.algos,
                threshold=c.threshold,
                train_ranges=c.dr_ranges,
            )
        )
    if report.curves:
        written.append(
            plot_training_curves(
                report.curves,
                out / "training_curves.png",
                labels=c.labels,
                title=f"{c.task.name}: training curves (nominal task; median, 25-75% over seeds)",
                max_reward=c.task.max_episode_reward,
                algo_order=c.algos,
                threshold=c.threshold,
            )
        )
    return written


def report_folder(
    folder: str | Path,
    threshold: float | str | None = "auto",
    alt_quantile: float | str | None = "auto",
    use_settings: bool = True,
) -> tuple[Report, list[Path]]:
    """Recompute every table and figure of a results folder from its ``cells.jsonl`` and write them there.

    The rows are all the folder's cells (a folder that also holds cells of an earlier, larger sweep reports
    those too). With ``use_settings``, the report settings and expected grid come from the folder's
    ``sweep.json`` when it has one; the tables then equal those the sweep wrote.

    :param folder: the results folder
    :param threshold: ``nominal_threshold`` override (see :func:`context_from_rows`)
    :param alt_quantile: ``alt_quantile`` override (see :func:`context_from_rows`)
    :param use_settings: read ``sweep.json``'s settings (False: from the rows and the task defaults only)
    :return: ``(report, written files)``
    :raises FileNotFoundError: when the folder has no ``cells.jsonl``
    :raises ValueError: when it has no rows
    """
    from sb3_uduc.evaluation.cells import read_rows

    folder = Path(folder)
    path = folder / "cells.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file (--report-only needs a results folder of a sweep)")
    rows = read_rows(path)
    settings = None
    meta = folder / "sweep.json"
    if use_settings and meta.is_file():
        settings = json.loads(meta.read_text()).get("config")
    context = context_from_rows(rows, threshold, alt_quantile, settings)
    report = compute_report(rows, context)
    return report, write_report(report, folder)


# ------------------------------------------------------------------------------------------ text tables


def _nominal_text(report: Report, algo: str, rich: bool) -> str:
    nom = report.nominal_algo.get(algo)
    if nom is None:
        return "-"
    text = f"{nom['median']:.0f}"
    if nom["n_seeds"] > 1:
        text += f" ({nom['min']:.0f}-{nom['max']:.0f})"
    if nom["n_below"] and report.context.threshold is not None:
        mark = f" † {nom['n_below']}/{nom['n_seeds']}"
        text += f"[red]{mark}[/red]" if rich else mark
    return text


def _auc_text(r: Mapping[str, Any], key: str = "robust_auc", spread: bool = True) -> str:
    text = f"{r[key]:.3f}"
    if spread and r["n_seeds"] > 1:
        text += f" ({r['seed_min']:.3f}-{r['seed_max']:.3f})"
    if not r["complete"]:
        text += " (partial)"
    return text


def _footnotes(report: Report) -> list[str]:
    c = report.context
    notes = [
        "Robust-AUC of the median curve (episodes pooled over seeds; the headline, as plotted); in brackets "
        "min-max of the per-seed Robust-AUC. nominal return: median over seeds of each seed's median "
        "nominal return (min-max over seeds)."
    ]
    if c.threshold is not None and any(n["n_below"] for n in report.nominal_algo.values()):
        notes.append(
            f"† k/N: k of the N training seeds have a nominal median return below {c.threshold:g}: they did "
            "not learn the nominal task, and their robustness numbers measure nothing."
        )
    if c.dr_ranges:
        from sb3_uduc.evaluation.algorithms import ALGORITHMS
        from sb3_uduc.evaluation.dr import describe_dr_ranges

        dr = [c.labels.get(a, a) for a in c.algos if a in ALGORITHMS and ALGORITHMS[a].randomized]
        notes.append(
            f"+DR ({', '.join(dr) or 'the DR learners'}): trained with domain randomization, new physics "
            f"drawn at every episode: {describe_dr_ranges(c.dr_ranges)} (U uniform, logU log-uniform; "
            "shaded in curves.png); their nominal return and every test are on the fixed envs, as for the "
            "others."
        )
    return notes


def _best(auc: Iterable[Mapping[str, Any]], key: str) -> dict[str, float]:
    best: dict[str, float] = {}
    for r in auc:
        v = r.get(key, float("nan"))
        if not math.isnan(v):
            best[r["param"]] = max(best.get(r["param"], -math.inf), v)
    return best


def robust_auc_rich_table(
    auc: Sequence[Mapping[str, Any]],
    labels: Mapping[str, str],
    params: Sequence[str],
    headers: Mapping[str, str] | None = None,
    report: Report | None = None,
) -> Any:
    """Robust-AUC per algorithm x parameter as a ``rich`` table (best per column in bold).

    Each cell shows the Robust-AUC of the median curve (the headline) and, with more than one seed, the
    min-max of the per-seed Robust-AUC; with a ``report``, a nominal-return column and its † marks.

    :param auc: Robust-AUC rows
    :param labels: algorithm -> label
    :param params: column order
    :param headers: parameter -> column title (default: the parameter name)
    :param report: the report the rows belong to (for the nominal returns and the footnotes)
    :return: a :class:`rich.table.Table`
    """
    from rich.table import Table

    caption = " ".join(_footnotes(report)) if report is not None else None
    table = Table(title="Robust-AUC (median curve; min-max over seeds)", caption=caption)
    table.add_column("algorithm", no_wrap=True)
    if report is not None:
        table.add_column("nominal return", justify="right")
    for p in params:
        table.add_column((headers or {}).get(p, p), justify="right")
    table.add_column("mean", justify="right")
    algos = list(dict.fromkeys(r["algo"] for r in auc))
    by = {(r["algo"], r["param"]): r for r in auc}
    best = _best(auc, "robust_auc")
    for a in algos:
        cells, vals = [], []
        for p in params:
            r = by.get((a, p))
            if r is None or math.isnan(r["robust_auc"]):
                cells.append("-")
                continue
            text = _auc_text(r)
            cells.append(f"[bold]{text}[/bold]" if r["robust_auc"] == best.get(p) else text)
            vals.append(r["robust_auc"])
        mean = f"{sum(vals) / len(vals):.3f}" if vals else "-"
        first = [_nominal_text(report, a, rich=True)] if report is not None else []
        table.add_row(labels.get(a, a), *first, *cells, mean)
    return table


def _signed(x: float) -> str:
    return f"{x:+.3f}"


def _paired_text(r: Mapping[str, Any]) -> str:
    if math.isnan(r["diff_mean"]):
        return "-"
    text = _signed(r["diff_mean"])
    if math.isnan(r["ci_lo"]):
        return f"{text} (n={r['n_pairs']}, no interval)"
    return f"{text} [{_signed(r['ci_lo'])}, {_signed(r['ci_hi'])}] (n={r['n_pairs']})"


def _paired_caption(report: Report, extra: bool = False) -> str:
    c = report.context
    n = max((r["n_pairs"] for r in report.paired), default=0)
    confidence = report.paired[0]["confidence"] if report.paired else 0.95
    to = "(row: algorithm - baseline)" if extra else f"to {c.labels.get(c.baseline, c.baseline)}"
    text = (
        f"mean over seeds of the paired per-seed Robust-AUC difference {to} "
        f"(both models of a seed meet the same evaluation episodes), [{100 * confidence:g}% percentile "
        f"bootstrap interval over seeds: {c.n_resamples} resamples, seed {c.bootstrap_seed}]"
    )
    if n < 2:
        text += "; with one seed there is no interval."
    elif n < 10:
        distinct = math.comb(2 * n - 1, n)
        text += (
            f"; with n={n} seeds the bootstrap has only {distinct} distinct resamples: the interval is coarse, "
            "read it as a rough range, not a test."
        )
    return text


def _paired_rows(report: Report, extra: bool) -> list[tuple[str, list[str]]]:
    """``(row label, cells)`` of the differences to the baseline (``extra=False``, in algorithm order) or of
    the :attr:`ReportContext.pairs` (``extra=True``, in their order)."""
    c = report.context
    by = {(r["algo"], r["baseline"], r["param"]): r for r in report.paired}
    if extra:
        pairs = [(a, b) for a, b in c.pairs if b != c.baseline]
    else:
        pairs = [(a, c.baseline) for a in c.algos]
    out = []
    for a, b in pairs:
        if not any((a, b, p) in by for p in c.params):
            continue
        cells = [_paired_text(by[(a, b, p)]) if (a, b, p) in by else "-" for p in c.params]
        out.append((f"{c.labels.get(a, a)} - {c.labels.get(b, b)}", cells))
    return out


#: Title of the table of :data:`EXTRA_PAIRS` differences.
_EXTRA_TITLE = "paired Robust-AUC differences of the domain-randomization comparison"


def paired_rich_table(report: Report, extra: bool = False) -> Any:
    """The paired differences to the baseline as a ``rich`` table (one row per algorithm).

    :param report: the report
    :param extra: the table of the further pairs (:attr:`ReportContext.pairs`) instead
    :return: a :class:`rich.table.Table`
    """
    from rich.table import Table

    c = report.context
    base = c.labels.get(c.baseline, c.baseline)
    title = _EXTRA_TITLE if extra else f"paired Robust-AUC difference to {base}"
    table = Table(title=title, caption=_paired_caption(report, extra))
    table.add_column("difference" if extra else "algorithm", no_wrap=True)
    for p in c.params:
        table.add_column(c.headers[p], justify="right")
    for label, cells in _paired_rows(report, extra):
        table.add_row(label, *cells)
    return table


def markdown_report(report: Report) -> str:
    """The Robust-AUC table, the paired differences and (with ``alt_quantile``) the alternative Robust-AUC,
    as Markdown with their footnotes (``robust_auc.md``).

    :param report: the report
    :return: Markdown text
    """
    c = report.context
    heads = [c.headers[p] for p in c.params]
    by = {(r["algo"], r["param"]): r for r in report.auc}
    lines = [
        f"### Robust-AUC on {c.task.name} (median curve: the headline)",
        "",
        "| algorithm | nominal return | " + " | ".join(heads) + " | mean |",
        "| --- | ---: |" + " ---: |" * (len(heads) + 1),
    ]
    best = _best(report.auc, "robust_auc")
    for a in c.algos:
        if not any((a, p) in by for p in c.params):
            continue
        cells, vals = [], []
        for p in c.params:
            r = by.get((a, p))
            if r is None or math.isnan(r["robust_auc"]):
                cells.append("-")
                continue
            text = _auc_text(r)
            cells.append(f"**{text}**" if r["robust_auc"] == best.get(p) else text)
            vals.append(r["robust_auc"])
        mean = f"{sum(vals) / len(vals):.3f}" if vals else "-"
        lines.append(
            f"| {c.labels.get(a, a)} | {_nominal_text(report, a, rich=False)} | "
            + " | ".join(cells)
            + f" | {mean} |"
        )
    lines += [""] + [f"{note}" for note in _footnotes(report)] + [""]
    base = c.labels.get(c.baseline, c.baseline)
    for extra, title in ((False, f"Paired Robust-AUC difference to {base}"), (True, _EXTRA_TITLE)):
        rows = _paired_rows(report, extra)
        if not rows:
            continue
        lines += [
            f"### {title[0].upper()}{title[1:]}",
            "",
            "| difference | " + " | ".join(heads) + " |",
            "| --- |" + " ---: |" * len(heads),
        ]
        lines += [f"| {label} | " + " | ".join(cells) + " |" for label, cells in rows]
        lines += ["", _paired_caption(report, extra), ""]
    if c.alt_quantile is not None:
        q = f"{100 * c.alt_quantile:g}%"
        lines += [
            f"### Robust-AUC of the {q} quantile curve (alternative reading; not the headline)",
            "",
            "| algorithm | " + " | ".join(heads) + " |",
            "| --- |" + " ---: |" * len(heads),
        ]
        for a in c.algos:
            if not any((a, p) in by for p in c.params):
                continue
            cells = [
                _auc_text(by[(a, p)], "robust_auc_alt", spread=False)
                if (a, p) in by and not math.isnan(by[(a, p)]["robust_auc_alt"])
                else "-"
                for p in c.params
            ]
            lines.append(f"| {c.labels.get(a, a)} | " + " | ".join(cells) + " |")
        lines += [
            "",
            f"Robust-AUC of the {q} quantile of the episode returns pooled over seeds and episodes per tested "
            "value.",
            "",
        ]
    return "\n".join(lines)


def print_report(report: Report, console: Any) -> None:
    """Print the Robust-AUC table, the paired differences and the alternative Robust-AUC to a console.

    :param report: the report
    :param console: a :class:`rich.console.Console`
    """
    c = report.context
    console.print(robust_auc_rich_table(report.auc, c.labels, c.params, c.headers, report=report))
    if _paired_rows(report, extra=False):
        console.print(paired_rich_table(report))
    if _paired_rows(report, extra=True):
        console.print(paired_rich_table(report, extra=True))
    if c.alt_quantile is not None:
        from rich.table import Table

        table = Table(title=f"Robust-AUC of the {100 * c.alt_quantile:g}% quantile curve (alternative)")
        table.add_column("algorithm", no_wrap=True)
        for p in c.params:
            table.add_column(c.headers[p], justify="right")
        by = {(r["algo"], r["param"]): r for r in report.auc}
        for a in c.algos:
            if any((a, p) in by for p in c.params):
                table.add_row(
                    c.labels.get(a, a),
                    *(f"{by[(a, p)]['robust_auc_alt']:.3f}" if (a, p) in by else "-" for p in c.params),
                )
        console.print(table)
