"""The summary of a model-level check: one row per setting, means over seeds and ratios to its baseline
(:func:`summarize`; :mod:`sb3_uduc.model_check.report` writes it, :mod:`sb3_uduc.model_check.tune` screens it)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sb3_uduc.model_check.check import parse_setting

__all__ = ["NOMINAL", "SUMMARY_COLUMNS", "summarize"]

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
