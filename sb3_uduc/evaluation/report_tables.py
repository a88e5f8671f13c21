"""The text tables of a sweep's report: ``rich`` tables for the console and ``robust_auc.md``.

:func:`robust_auc_rich_table` (Robust-AUC per algorithm x parameter, nominal returns, footnotes),
:func:`paired_rich_table` (the paired differences), :func:`markdown_report` (all of them in Markdown, the
``robust_auc.md`` of :func:`~sb3_uduc.evaluation.report.write_report`) and :func:`print_report` (all of them
to a console).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sb3_uduc.evaluation.report import Report

__all__ = ["markdown_report", "paired_rich_table", "print_report", "robust_auc_rich_table"]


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
        from sb3_uduc.envs.randomized.dr_ranges import describe_dr_ranges
        from sb3_uduc.evaluation.algorithms import ALGORITHMS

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
    to = "(row: algorithm - baseline)" if extra else f"to {_main_baseline(report)}"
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


def _shown_pairs(report: Report, extra: bool) -> list[tuple[str, str]]:
    """The ``(algo, baseline)`` pairs of a table that have a row: each algorithm against MBPO on its learner
    (``extra=False``, in algorithm order) or the
    :attr:`~sb3_uduc.evaluation.report_context.ReportContext.pairs` (``extra=True``, in their order)."""
    c = report.context
    if extra:
        pairs = [(a, b) for a, b in c.pairs if b != c.baseline_of(a)]
    else:
        pairs = [(a, c.baseline_of(a)) for a in c.algos]
    have = {(r["algo"], r["baseline"]) for r in report.paired if r["param"] in c.params}
    return [pair for pair in pairs if pair in have]


def _main_baseline(report: Report) -> str:
    """What the main paired differences subtract, in words: ``MBPO`` when every row has the same baseline,
    ``the same learner's MBPO`` when the sweep has several learners (``td3-uduc - td3-nll``)."""
    c = report.context
    baselines = {b for _, b in _shown_pairs(report, extra=False)}
    if len(baselines) > 1:
        return f"the same learner's {c.labels.get(c.baseline, c.baseline)}"
    base = baselines.pop() if baselines else c.baseline
    return c.labels.get(base, base)


def _paired_rows(report: Report, extra: bool) -> list[tuple[str, list[str]]]:
    """``(row label, cells)`` of the rows of a paired table (:func:`_shown_pairs`)."""
    c = report.context
    by = {(r["algo"], r["baseline"], r["param"]): r for r in report.paired}
    out = []
    for a, b in _shown_pairs(report, extra):
        cells = [_paired_text(by[(a, b, p)]) if (a, b, p) in by else "-" for p in c.params]
        out.append((f"{c.labels.get(a, a)} - {c.labels.get(b, b)}", cells))
    return out


#: Title of the table of :data:`~sb3_uduc.evaluation.report_context.EXTRA_PAIRS` differences.
_EXTRA_TITLE = "further paired Robust-AUC differences (UDUC against L2 / FDIV, domain randomization)"


def paired_rich_table(report: Report, extra: bool = False) -> Any:
    """The paired differences to MBPO on each algorithm's learner as a ``rich`` table (one row per algorithm).

    :param report: the report
    :param extra: the table of the further pairs
        (:attr:`~sb3_uduc.evaluation.report_context.ReportContext.pairs`) instead
    :return: a :class:`rich.table.Table`
    """
    from rich.table import Table

    c = report.context
    title = _EXTRA_TITLE if extra else f"paired Robust-AUC difference to {_main_baseline(report)}"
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
    base = _main_baseline(report)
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
