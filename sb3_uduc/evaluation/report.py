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
* ``seed_curves.csv`` -- per ``(algo, param, value)``: median and quartiles over seeds of each seed's median
  episode return (:func:`~sb3_uduc.evaluation.aggregate.seed_curve_table`);
* ``paired.csv`` -- per ``(algo, param)``: the paired per-seed difference to MBPO on the same learner
  (``uduc - nll``, ``sac - nll``, ``uduc-dr - nll``; ``td3-uduc - td3-nll``, ``tqc - tqc-nll``: column
  ``baseline``, :meth:`~sb3_uduc.evaluation.report_context.ReportContext.baseline_of`), its mean and a seeded
  percentile-bootstrap interval over seeds; also the pairs of
  :data:`~sb3_uduc.evaluation.report_context.EXTRA_PAIRS` that the sweep has (``uduc - l2``, ``uduc - fdiv``,
  and with domain-randomization learners ``uduc-dr - nll-dr``, ``uduc - sac-dr``, ...);
* ``paired_standing.csv`` -- with a nominal threshold: the pairs of ``paired.csv`` on the seeds where both
  policies learned the nominal task, raw and relative to each policy's own nominal return, with the plain
  answer (:mod:`~sb3_uduc.evaluation.standing`);
* ``nominal.csv`` -- per training cell: nominal return (``nominal_episodes`` deterministic episodes on the
  training env after training) and whether it is below the threshold;
* ``training_curves.csv`` / ``training_curves.png`` -- when the training cells recorded curves
  (``train_eval_freq > 0``): return vs env steps, median and IQR over seeds (the paper's Fig. 4);
* ``curves.png`` -- testing curves (the paper's Fig. 5: median and 25-75% band, dashed nominal line,
  Robust-AUC in the legend, algorithms that did not learn the nominal task drawn dotted / dashed);
* ``curves_seeds.png`` -- the same figure over seeds (``seed_curves.csv``: the median and IQR over seeds of each
  seed's median return; the legend gives the median of the per-seed Robust-AUC);
* ``rliable.csv`` / ``performance_profile.png`` -- with the ``[stats]`` extra (rliable): IQM, median and mean of
  the per-seed Robust-AUC over the parameters with stratified-bootstrap intervals, the probability of
  improvement of each pair above, and the performance profile (:mod:`~sb3_uduc.evaluation.rliable_stats`);
* ``robust_auc.md`` -- the Robust-AUC and paired-difference tables in Markdown, with their footnotes (and
  the DR training ranges when the sweep has DR learners; ``curves.png`` shades them).
"""

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_uduc.evaluation.aggregate import (
    nominal_by_algo,
    nominal_table,
    order_key,
    robust_auc_table,
    seed_auc_table,
    seed_curve_table,
    summarize,
    training_curve_table,
)
from sb3_uduc.evaluation.atomic_files import atomic_write_text
from sb3_uduc.evaluation.csv_format import (
    ALT_AUC_FIELDS,
    AUC_FIELDS,
    CURVE_FIELDS,
    NOMINAL_FIELDS,
    PAIRED_FIELDS,
    SEED_AUC_FIELDS,
    SEED_CURVE_FIELDS,
    SUMMARY_FIELDS,
    format_csv,
)
from sb3_uduc.evaluation.paired import paired_differences
from sb3_uduc.evaluation.report_context import ReportContext, context_from_rows
from sb3_uduc.evaluation.report_tables import markdown_report
from sb3_uduc.evaluation.standing import STANDING_FIELDS, standing_paired

__all__ = ["Report", "compute_report", "report_folder", "write_report"]


@dataclass
class Report:
    """The tables of a sweep (see the module docstring for their columns).

    :param context: what they were computed with
    :param summary: per ``(algo, param, value)``, over the pooled episodes
    :param seed_curves: per ``(algo, param, value)``, over seeds of each seed's median return
    :param auc: per ``(algo, param)``
    :param seed_auc: per ``(algo, param, seed)``
    :param paired: per ``(algo, param)``, against MBPO on the algorithm's learner
        (:meth:`~sb3_uduc.evaluation.report_context.ReportContext.baseline_of`), then per ``(algo, baseline,
        param)`` of :attr:`~sb3_uduc.evaluation.report_context.ReportContext.pairs`
    :param nominal: per training cell
    :param nominal_algo: per algorithm
    :param curves: training curves per ``(algo, env steps)``
    :param standing: per ``(algo, baseline, param)`` of the pairs above, on the seeds where both policies stand
        (:func:`~sb3_uduc.evaluation.standing.standing_paired`; only with a nominal threshold)
    """

    context: ReportContext
    summary: list[dict[str, Any]] = field(default_factory=list)
    seed_curves: list[dict[str, Any]] = field(default_factory=list)
    auc: list[dict[str, Any]] = field(default_factory=list)
    seed_auc: list[dict[str, Any]] = field(default_factory=list)
    paired: list[dict[str, Any]] = field(default_factory=list)
    nominal: list[dict[str, Any]] = field(default_factory=list)
    nominal_algo: dict[str, dict[str, Any]] = field(default_factory=dict)
    curves: list[dict[str, Any]] = field(default_factory=list)
    standing: list[dict[str, Any]] = field(default_factory=list)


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
    by_baseline: dict[str, list[str]] = {}  # each algorithm against MBPO on its own learner
    for algo in dict.fromkeys(r["algo"] for r in seed_auc):
        by_baseline.setdefault(c.baseline_of(algo), []).append(algo)
    paired: list[dict[str, Any]] = []
    for baseline, algos in by_baseline.items():
        paired += paired_differences(
            seed_auc,
            baseline,
            c.n_resamples,
            c.bootstrap_seed,
            algo_order=c.algos,
            param_order=c.params,
            algos=algos,
        )
    paired.sort(key=lambda r: order_key(r, c.algos, c.params))
    for algo, baseline in c.pairs:
        if baseline != c.baseline_of(algo):  # (x, nll) is in the main table already
            paired += paired_differences(
                seed_auc, baseline, c.n_resamples, c.bootstrap_seed, param_order=c.params, algos=[algo]
            )
    standing = []
    if c.threshold is not None:
        pairs = list(dict.fromkeys((r["algo"], r["baseline"]) for r in paired))
        standing = standing_paired(
            seed_auc, nominal, pairs, c.threshold, max_reward, c.n_resamples, c.bootstrap_seed, c.params
        )
    return Report(
        context=c,
        standing=standing,
        summary=summarize(evals, c.algos, c.params),
        seed_curves=seed_curve_table(evals, c.algos, c.params),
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
        "seed_curves.csv": format_csv(report.seed_curves, SEED_CURVE_FIELDS),
        "paired.csv": format_csv(report.paired, PAIRED_FIELDS),
        "nominal.csv": format_csv(report.nominal, NOMINAL_FIELDS),
        "robust_auc.md": markdown_report(report),
    }
    if report.curves:
        texts["training_curves.csv"] = format_csv(report.curves, CURVE_FIELDS)
    if report.standing:
        texts["paired_standing.csv"] = format_csv(report.standing, STANDING_FIELDS)
    written = []
    for name, text in texts.items():
        atomic_write_text(out / name, text)
        written.append(out / name)
    # The paper's Fig. 5 (episodes pooled over seeds), then the same over seeds (each seed's median curve).
    figures = (
        (report.summary, report.auc, "curves.png", "testing curves (median, 25-75%)"),
        (
            report.seed_curves,
            [{**r, "robust_auc": r["seed_median"]} for r in report.auc],
            "curves_seeds.png",
            "testing curves over seeds (each seed's median; median, 25-75% over seeds)",
        ),
    )
    for rows, auc, name, title in figures:
        if rows:
            written.append(
                plot_testing_curves(
                    rows,
                    auc,
                    out / name,
                    nominal=c.nominal,
                    labels=c.labels,
                    title=f"{c.task.name}: {title}",
                    max_reward=c.task.max_episode_reward,
                    param_order=c.params,
                    algo_order=c.algos,
                    threshold=c.threshold,
                    train_ranges=c.dr_ranges,
                )
            )
    written += _rliable_files(report, out)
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


def _rliable_files(report: Report, out: Path) -> list[Path]:
    """``rliable.csv`` and ``performance_profile.png`` when the ``[stats]`` extra is installed (else none)."""
    from sb3_uduc.evaluation.rliable_stats import rliable_available, write_rliable

    if not report.seed_auc or not rliable_available():
        return []
    c = report.context
    # A resumed sweep with failed cells has algorithms without a complete seed yet: they wait for the rerun.
    complete = {r["algo"] for r in report.seed_auc if r["complete"] and math.isfinite(r["robust_auc"])}
    algos = [a for a in c.algos if a in complete]
    if not algos:
        return []
    pairs = [(a, c.baseline_of(a)) for a in algos if c.baseline_of(a) != a and c.baseline_of(a) in algos]
    pairs += [p for p in c.pairs if p not in pairs and p[0] in algos and p[1] in algos]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch's RandomState deprecation, inside rliable
        return write_rliable(report.seed_auc, out, algos, pairs, labels=c.labels, seed=c.bootstrap_seed)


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
    from sb3_uduc.evaluation.cell_store import read_rows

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
