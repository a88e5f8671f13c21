"""The check's tables and figures: ``results.csv`` (one row per setting, seed and set), ``summary.csv`` and
``summary.md`` (one row per setting, against its unregularized baseline), ``screen.md`` (the coefficient
screen's verdicts, per-parameter best-member errors) and ``<param>.png`` per parameter.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_uduc.model_check.check import parse_setting
from sb3_uduc.model_check.metrics import METRICS
from sb3_uduc.model_check.summary import (
    NOMINAL,
    SUMMARY_COLUMNS,
    _perturbed,
    summarize,
)

__all__ = ["SUMMARY_COLUMNS", "summarize", "write_report"]


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if not np.isfinite(value) else f"{value:.4g}"
    return str(value)


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for r in rows:
            writer.writerow([_fmt(r.get(c, "")) for c in columns])


def markdown_table(summary: Sequence[Mapping[str, Any]], columns: Sequence[str] = SUMMARY_COLUMNS) -> str:
    """The summary as a Markdown table.

    :param summary: :func:`summarize`'s rows
    :param columns: which columns
    :return: the table text
    """
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in columns) + " |" for r in summary]
    return "\n".join(lines) + "\n"


def write_report(
    rows: Sequence[Mapping[str, Any]], out: str | Path, nominal_values: Mapping[str, float] | None = None
) -> list[Path]:
    """Write ``results.csv``, ``summary.csv``, ``summary.md`` and one PNG per perturbed parameter.

    :param rows: the check's rows
    :param out: the folder
    :param nominal_values: parameter -> its nominal value (a vertical line in the figures)
    :return: the files written
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    detail_cols = [
        "setting",
        "loss",
        "reg_coef",
        "uduc_tau",
        "nll_reduction",
        "seed",
        "set",
        "param",
        "value",
        *METRICS,
    ]
    detail = []
    for r in rows:
        for name, s in r.get("sets", {}).items():
            detail.append({**{k: r[k] for k in detail_cols[:6]}, "set": name, **s})
    written = [out / "results.csv", out / "summary.csv", out / "summary.md", out / "screen.md"]
    _write_csv(written[0], detail_cols, detail)
    summary = summarize(rows)
    _write_csv(written[1], SUMMARY_COLUMNS, summary)
    written[2].write_text(markdown_table(summary), encoding="utf-8")
    written[3].write_text(screen_markdown(rows, screen_verdicts(rows)), encoding="utf-8")
    written += _plots(rows, out, nominal_values or {})
    return written


def _plots(rows: Sequence[Mapping[str, Any]], out: Path, nominal_values: Mapping[str, float]) -> list[Path]:
    """Per parameter: the baseline's absolute figures (top) and every setting's ratio to its baseline (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_key = {(r["setting"], int(r["seed"])): r for r in rows if "sets" in r}
    # param -> setting -> value -> metric -> [per-seed ratio to the baseline of the same seed and set]
    ratios: dict[str, dict[str, dict[float, dict[str, list[float]]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    )
    absolute: dict[str, dict[str, dict[float, dict[str, list[float]]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    )
    for (key, seed), r in by_key.items():
        base_key = parse_setting(key).baseline.key
        base = by_key.get((base_key, seed))
        for name, st in _perturbed(r).items():
            if "param" not in st:
                continue
            param, value = str(st["param"]), float(st["value"])
            for m in METRICS:
                absolute[param][key][value][m].append(float(st[m]))
                if base is not None and name in base["sets"] and base["sets"][name][m]:
                    ratios[param][key][value][m].append(float(st[m]) / float(base["sets"][name][m]))
    panels = (
        ("ens_mse", "ensemble-mean error"),
        ("best_member_mse", "best member's error"),
        ("disagreement", "disagreement (std of member means)"),
    )
    cmap = plt.get_cmap("tab20")
    files = []
    for param, by_setting in ratios.items():
        settings = list(by_setting)
        colors = {k: cmap(i % 20) for i, k in enumerate(settings)}
        fig, axes = plt.subplots(2, len(panels), figsize=(4.4 * len(panels) + 2.2, 6.4), squeeze=False)
        for col, (metric, title) in enumerate(panels):
            top, bottom = axes[0][col], axes[1][col]
            for key in settings:
                xs = sorted(by_setting[key])
                if parse_setting(key).loss == "nll":
                    ys = [np.mean(absolute[param][key][x][metric]) for x in xs]
                    top.plot(xs, ys, marker="o", ms=3, color=colors[key], label=key)
                    continue
                ys = [np.mean(by_setting[key][x][metric]) for x in xs]
                bottom.plot(xs, ys, marker="o", ms=3, color=colors[key], label=key)
            bottom.axhline(1.0, color="black", lw=0.8)
            bottom.set_yscale("log")
            bottom.set_ylim(0.5, 2.0)
            top.set_title(f"{title}: baseline", fontsize=9)
            bottom.set_title(f"{title}: x baseline (clipped to 0.5-2)", fontsize=9)
            bottom.set_xlabel(param)
            for ax in (top, bottom):
                if param in nominal_values:
                    ax.axvline(nominal_values[param], color="grey", ls=":", lw=1)
        axes[1][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
        axes[0][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
        fig.suptitle(
            f"model-level check: {param} (standardized units, mean over fit seeds; dotted: nominal value)",
            fontsize=10,
        )
        fig.tight_layout()
        path = out / f"{param}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)
    return files


def screen_verdicts(rows: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """The screen's verdict (:func:`~sb3_uduc.model_check.tune.screen`, default thresholds) of every regularized
    setting in the rows.

    :param rows: the check's rows
    :return: setting -> ``"candidate"``, ``"inert"``, ``"degrades"`` or ``"diverged"``
    """
    from sb3_uduc.model_check.tune import screen

    groups = {(s.loss, s.uduc_tau, s.nll_reduction) for s in map(parse_setting, {r["setting"] for r in rows})}
    out: dict[str, str] = {}
    for loss, tau, reduction in sorted(groups):
        if loss == "nll" or not any(
            parse_setting(r["setting"]) == parse_setting(f"nll:reduction={reduction}") and "sets" in r
            for r in rows
        ):
            continue
        out.update({res.setting: res.verdict for res in screen(rows, loss, tau, reduction)})
    return out


def screen_markdown(rows: Sequence[Mapping[str, Any]], verdicts: Mapping[str, str] | None = None) -> str:
    """Per setting: nominal R^2, the perturbed-set disagreement and the best member's error per parameter, each
    relative to the baseline's (same seed), and the screen's verdict where given.

    :param rows: the check's rows
    :param verdicts: setting -> verdict (:attr:`~sb3_uduc.model_check.tune.ScreenResult.verdict`)
    :return: a Markdown table
    """
    params = list(
        dict.fromkeys(str(s["param"]) for r in rows for s in _perturbed(r).values() if "param" in s)
    )
    by_setting: dict[str, dict[int, Mapping[str, Any]]] = defaultdict(dict)
    for r in rows:
        if "sets" in r:
            by_setting[r["setting"]][int(r["seed"])] = r
    head = [
        "setting",
        "verdict",
        "nominal R²",
        "Δ R²",
        "disagreement ×",
        *(f"best member × {p}" for p in params),
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    order = {"nll": 0, "l2": 1, "fdiv": 2, "uduc": 3}

    def sort_key(key: str) -> tuple:
        st = parse_setting(key)
        return (st.nll_reduction, st.loss != "nll", order[st.loss], st.uduc_tau, st.reg_coef)

    for key in sorted(by_setting, key=sort_key):
        seeds = by_setting[key]
        base = by_setting.get(parse_setting(key).baseline.key, {})
        paired = [(r, base[s]) for s, r in seeds.items() if s in base]

        def ratio(metric: str, param: str | None = None, paired: list = paired) -> float:
            vals = []
            for r, b in paired:
                a, c = _perturbed(r), _perturbed(b)
                vals += [
                    a[n][metric] / c[n][metric]
                    for n in a
                    if n in c and (param is None or str(a[n].get("param")) == param)
                ]
            return float(np.mean(vals)) if vals else float("nan")

        r2 = float(np.mean([r["sets"][NOMINAL]["r2"] for r in seeds.values()]))
        d_r2 = (
            float(np.mean([r["sets"][NOMINAL]["r2"] - b["sets"][NOMINAL]["r2"] for r, b in paired]))
            if paired
            else float("nan")
        )
        cells = [key, (verdicts or {}).get(key, "baseline" if key == parse_setting(key).baseline.key else ""),
                 f"{r2:.3f}", f"{d_r2:+.3f}", f"{ratio('disagreement'):.3g}",
                 *(f"{ratio('best_member_mse', p):.3g}" for p in params)]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
