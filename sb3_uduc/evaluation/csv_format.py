"""The columns of the sweep's CSV tables and their fixed-decimal formatting (:func:`format_csv`).

The writers sort rows and format floats with a fixed number of decimals (rewards 2, Robust-AUC and its
differences 4, parameter values, quantiles and thresholds 6 significant digits) so that an interrupted and
resumed sweep writes byte-identical files.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "ALT_AUC_FIELDS",
    "AUC_FIELDS",
    "CURVE_FIELDS",
    "NOMINAL_FIELDS",
    "PAIRED_FIELDS",
    "SEED_AUC_FIELDS",
    "SEED_CURVE_FIELDS",
    "SUMMARY_FIELDS",
    "format_csv",
]


SUMMARY_FIELDS = (
    "algo", "param", "value", "env_id", "n_seeds", "n_episodes", "median", "q25", "q75", "mean", "std", "min", "max",
)  # fmt: skip
AUC_FIELDS = (
    "algo", "param", "n_values", "value_lo", "value_hi", "n_seeds", "robust_auc",
    "seed_median", "seed_q25", "seed_q75", "seed_min", "seed_max", "seed_mean", "seed_std", "complete",
    "nominal_median", "nominal_below", "nominal_seeds",
)  # fmt: skip
#: extra columns of ``robust_auc.csv`` when an ``alt_quantile`` is set
ALT_AUC_FIELDS = ("alt_quantile", "robust_auc_alt")
SEED_CURVE_FIELDS = ("algo", "param", "value", "env_id", "n_seeds", "median", "q25", "q75")
SEED_AUC_FIELDS = ("algo", "param", "seed", "n_values", "robust_auc", "complete")
PAIRED_FIELDS = (
    "algo", "baseline", "param", "n_pairs", "diff_mean", "diff_min", "diff_max", "ci_lo", "ci_hi",
    "confidence", "n_resamples",
)  # fmt: skip
NOMINAL_FIELDS = (
    "algo", "seed", "n_episodes", "median", "q25", "q75", "mean", "min", "max", "threshold", "below",
)  # fmt: skip
CURVE_FIELDS = ("algo", "timesteps", "n_seeds", "median", "q25", "q75")

_AUC_LIKE = {
    "robust_auc", "robust_auc_alt", "seed_median", "seed_q25", "seed_q75", "seed_mean", "seed_std", "seed_min",
    "seed_max", "diff_mean", "diff_min", "diff_max", "ci_lo", "ci_hi", "rel_diff_mean", "rel_ci_lo", "rel_ci_hi",
}  # fmt: skip
_SHORT_G = {"value", "value_lo", "value_hi", "alt_quantile", "confidence", "threshold"}


def _fmt(value: Any, field: str) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if np.isnan(value):
            return "nan"
        if field in _SHORT_G:
            return f"{float(value):.6g}"
        if field in _AUC_LIKE:
            return f"{float(value):.4f}"
        return f"{float(value):.2f}"
    return str(value)


def format_csv(rows: Iterable[Mapping[str, Any]], fields: Sequence[str]) -> str:
    """CSV text with fixed float formatting (rewards 2 decimals, Robust-AUC and its differences 4, parameter
    values, quantiles and thresholds 6 significant digits).

    :param rows: the rows
    :param fields: column names, in order
    :return: the CSV text (``\\n`` line endings)
    """
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(fields)
    for row in rows:
        writer.writerow([_fmt(row[f], f) for f in fields])
    return buf.getvalue()
