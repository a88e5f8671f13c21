"""The check's tables and figures: ``results.csv`` (one row per setting, seed and set), ``summary.csv`` and
``summary.md`` (one row per setting, against its unregularized baseline), and ``<param>.png`` per parameter.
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

__all__ = ["SUMMARY_COLUMNS", "summarize", "write_report"]

#: Columns of ``summary.csv``: nominal figures, perturbed-set means, and ratios to the baseline's (same seed).
SUMMARY_COLUMNS: tuple[str, ...] = (
    "setting",
    "seeds",
    "failed",
    "nominal_r2",
    "nominal_member_nll",
    "nominal_disagreement",
    "perturbed_ens_mse",
    "perturbed_best_member_mse",
    "perturbed_mixture_nll",
    "perturbed_disagreement",
    "perturbed_spearman",
    "d_nominal_r2",
    "disagreement_ratio",
    "best_member_mse_ratio",
    "ens_mse_ratio",
)

NOMINAL = "nominal"


def _perturbed(row: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    return {name: s for name, s in row.get("sets", {}).items() if name != NOMINAL}


def _mean_over_sets(row: Mapping[str, Any], metric: str) -> float:
    values = [s.get(metric, float("nan")) for s in _perturbed(row).values()]
    return float(np.mean(values)) if values else float("nan")


def summarize(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One summary row per setting: means over its seeds, and paired ratios to its baseline (``nll`` with the
    same NLL reduction, same seed).

    :param rows: the check's rows (:func:`~sb3_uduc.model_check.check.read_rows`)
    :return: rows with :data:`SUMMARY_COLUMNS`, in the order the settings first appear
    """
    by_setting: dict[str, dict[int, Mapping[str, Any]]] = defaultdict(dict)
    for r in rows:
        by_setting[r["setting"]][int(r["seed"])] = r
    out = []
    for key, seeds in by_setting.items():
        ok = {s: r for s, r in seeds.items() if "sets" in r}
        base_key = parse_setting(key).baseline.key
        base = by_setting.get(base_key, {})

        def mean(values: list[float]) -> float:
            return float(np.mean(values)) if values else float("nan")

        def nominal(r: Mapping[str, Any], metric: str) -> float:
            return float(r["sets"].get(NOMINAL, {}).get(metric, float("nan")))

        paired = [(r, base[s]) for s, r in ok.items() if s in base and "sets" in base[s]]
        row = {
            "setting": key,
            "seeds": len(ok),
            "failed": len(seeds) - len(ok),
            "nominal_r2": mean([nominal(r, "r2") for r in ok.values()]),
            "nominal_member_nll": mean([nominal(r, "member_nll") for r in ok.values()]),
            "nominal_disagreement": mean([nominal(r, "disagreement") for r in ok.values()]),
            "perturbed_ens_mse": mean([_mean_over_sets(r, "ens_mse") for r in ok.values()]),
            "perturbed_best_member_mse": mean([_mean_over_sets(r, "best_member_mse") for r in ok.values()]),
            "perturbed_mixture_nll": mean([_mean_over_sets(r, "mixture_nll") for r in ok.values()]),
            "perturbed_disagreement": mean([_mean_over_sets(r, "disagreement") for r in ok.values()]),
            "perturbed_spearman": mean([_mean_over_sets(r, "spearman") for r in ok.values()]),
            "d_nominal_r2": mean([nominal(r, "r2") - nominal(b, "r2") for r, b in paired]),
            "disagreement_ratio": mean([_ratio(r, b, "disagreement") for r, b in paired]),
            "best_member_mse_ratio": mean([_ratio(r, b, "best_member_mse") for r, b in paired]),
            "ens_mse_ratio": mean([_ratio(r, b, "ens_mse") for r, b in paired]),
        }
        out.append(row)
    return out


def _ratio(row: Mapping[str, Any], base: Mapping[str, Any], metric: str) -> float:
    """Mean over the perturbed sets of ``metric(row) / metric(base)``."""
    a, b = _perturbed(row), _perturbed(base)
    values = [a[n][metric] / b[n][metric] for n in a if n in b and b[n][metric] != 0]
    return float(np.mean(values)) if values else float("nan")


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
    written = [out / "results.csv", out / "summary.csv", out / "summary.md"]
    _write_csv(written[0], detail_cols, detail)
    summary = summarize(rows)
    _write_csv(written[1], SUMMARY_COLUMNS, summary)
    written[2].write_text(markdown_table(summary), encoding="utf-8")
    written += _plots(rows, out, nominal_values or {})
    return written


def _plots(rows: Sequence[Mapping[str, Any]], out: Path, nominal_values: Mapping[str, float]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # param -> setting -> value -> metric -> [per-seed values]
    data: dict[str, dict[str, dict[float, dict[str, list[float]]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    )
    for r in rows:
        for s in _perturbed(r).values():
            if "param" in s:
                for m in METRICS:
                    data[str(s["param"])][r["setting"]][float(s["value"])][m].append(float(s[m]))
    panels = (
        ("ens_mse", "ensemble-mean error"),
        ("best_member_mse", "best member's error"),
        ("disagreement", "disagreement (std of member means)"),
        ("mixture_nll", "mixture NLL per dim"),
    )
    files = []
    for param, by_setting in data.items():
        fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6))
        for ax, (metric, title) in zip(axes, panels, strict=True):
            for setting, by_value in by_setting.items():
                xs = sorted(by_value)
                ax.plot(xs, [np.mean(by_value[x][metric]) for x in xs], marker="o", ms=3, label=setting)
            if param in nominal_values:
                ax.axvline(nominal_values[param], color="grey", ls=":", lw=1)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel(param)
            if metric != "mixture_nll":
                ax.set_yscale("log")
        axes[0].legend(fontsize=7, loc="best")
        fig.suptitle(
            f"model-level check: {param} (standardized units, mean over fit seeds; dotted: nominal)",
            fontsize=10,
        )
        fig.tight_layout()
        path = out / f"{param}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)
    return files
