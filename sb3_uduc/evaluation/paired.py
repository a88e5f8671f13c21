"""Paired per-seed Robust-AUC differences to a baseline, with a seeded bootstrap interval over seeds.

Per ``(algo, param)`` against a baseline (``paired.csv``, :func:`paired_differences`): the per-seed
differences ``AUC_algo(seed) - AUC_baseline(seed)`` of :func:`~sb3_uduc.evaluation.aggregate.seed_auc_table`
-- paired, because both models of a seed meet the same evaluation episodes (common random numbers) -- their
mean and a seeded percentile-bootstrap interval over seeds (:func:`bootstrap_mean_ci`). Which baseline each
algorithm is compared with is the report's choice: MBPO on its own learner
(:meth:`sb3_uduc.evaluation.report_context.ReportContext.baseline_of`: ``uduc - nll``, ``td3-uduc - td3-nll``).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sb3_uduc.evaluation.aggregate import order_key

__all__ = ["bootstrap_mean_ci", "paired_differences"]


def bootstrap_mean_ci(
    diffs: ArrayLike, n_resamples: int = 10_000, seed: int = 0, confidence: float = 0.95
) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of ``diffs`` (resampled with replacement, seeded).

    The same ``seed`` and input give the same interval. With ``n`` values there are only ``C(2n-1, n)``
    distinct resamples (10 for ``n = 3``), so for a handful of seeds the interval is coarse.

    :param diffs: the paired per-seed differences, ``n >= 2`` finite values
    :param n_resamples: bootstrap resamples (>= 1)
    :param seed: seed of the resampling
    :param confidence: coverage in (0, 1), e.g. 0.95 for the 2.5% and 97.5% percentiles
    :return: ``(lo, hi)``
    :raises ValueError: for fewer than 2 values, non-finite values or bad settings
    """
    d = np.asarray(diffs, dtype=np.float64).ravel()
    if d.size < 2 or not np.all(np.isfinite(d)):
        raise ValueError(f"the bootstrap needs >= 2 finite differences, got {d.tolist()}")
    if int(n_resamples) < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples}")
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    rng = np.random.default_rng(int(seed))
    means = d[rng.integers(0, d.size, size=(int(n_resamples), d.size))].mean(axis=1)
    alpha = (1.0 - float(confidence)) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def paired_differences(
    seed_rows: Iterable[Mapping[str, Any]],
    baseline: str = "nll",
    n_resamples: int = 10_000,
    seed: int = 0,
    confidence: float = 0.95,
    algo_order: Sequence[str] = (),
    param_order: Sequence[str] = (),
    algos: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Paired per-seed Robust-AUC differences to a baseline, with a bootstrap interval over seeds.

    Pairs are the seeds that both the algorithm and the baseline have, with complete per-seed curves. Every
    ``(algo, param)`` group resamples with a fresh generator seeded by ``seed`` (results do not depend on the
    order of the groups).

    :param seed_rows: :func:`~sb3_uduc.evaluation.aggregate.seed_auc_table`
    :param baseline: the algorithm subtracted (MBPO: ``"nll"``)
    :param n_resamples: bootstrap resamples
    :param seed: bootstrap seed
    :param confidence: interval coverage
    :param algo_order: output order of the algorithms
    :param param_order: output order of the parameters
    :param algos: only these algorithms minus the baseline (``None``: every algorithm of the rows)
    :return: one dict per ``(algo, param)`` with :data:`~sb3_uduc.evaluation.csv_format.PAIRED_FIELDS` (``algo != baseline``); ``diff_*`` NaN
        without pairs, ``ci_*`` NaN with fewer than 2 pairs
    """
    auc: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)
    for r in seed_rows:
        if r["complete"] and not np.isnan(r["robust_auc"]):
            auc[(r["algo"], r["param"])][int(r["seed"])] = float(r["robust_auc"])
    nan = float("nan")
    out = []
    for (algo, param), mine in auc.items():
        base = auc.get((baseline, param))
        if algo == baseline or base is None or (algos is not None and algo not in algos):
            continue
        seeds = sorted(set(mine) & set(base))
        d = np.array([mine[s] - base[s] for s in seeds])
        lo, hi = bootstrap_mean_ci(d, n_resamples, seed, confidence) if d.size >= 2 else (nan, nan)
        out.append(
            {
                "algo": algo,
                "baseline": baseline,
                "param": param,
                "n_pairs": int(d.size),
                "diff_mean": float(d.mean()) if d.size else nan,
                "diff_min": float(d.min()) if d.size else nan,
                "diff_max": float(d.max()) if d.size else nan,
                "ci_lo": lo,
                "ci_hi": hi,
                "confidence": float(confidence),
                "n_resamples": int(n_resamples),
            }
        )
    return sorted(out, key=lambda r: order_key(r, algo_order, param_order))
