"""Robustness at matched nominal skill: paired differences on the seeds where BOTH policies learned the task.

The paper compares agents that "converge to almost the same episode reward" and then differ under
perturbation. A policy that never learned the nominal task has a low Robust-AUC for that reason alone, so a
pair of seeds where one of the two did not learn it compares competence, not robustness. For each
``(algo, baseline)`` pair and parameter this keeps the seeds whose nominal median return is at least the
sweep's ``nominal_threshold`` for both, and gives the paired per-seed Robust-AUC difference
(:func:`~sb3_uduc.evaluation.paired.paired_differences`) and the same for the Robust-AUC divided by each
policy's own nominal return (``rel_*``: the share of its nominal skill it keeps), with the plain answer:

- ``yes``: the interval of the paired difference is above 0 (``algo`` more robust);
- ``no``: it is below 0 (``algo`` less robust);
- ``within noise``: it contains 0;
- ``too few``: fewer than :data:`MIN_STANDING_PAIRS` seeds where both stand.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from sb3_uduc.evaluation.paired import paired_differences

__all__ = ["MIN_STANDING_PAIRS", "STANDING_FIELDS", "standing_paired"]

#: The fewest seeds where both policies stand for a plain answer (the study's pre-registered rule).
MIN_STANDING_PAIRS = 3

#: Columns of ``paired_standing.csv``.
STANDING_FIELDS: tuple[str, ...] = (
    "algo", "baseline", "param", "threshold", "n_standing_algo", "n_standing_baseline", "n_pairs",
    "diff_mean", "ci_lo", "ci_hi", "rel_diff_mean", "rel_ci_lo", "rel_ci_hi", "answer",
)  # fmt: skip


def _answer(n_pairs: int, lo: float, hi: float) -> str:
    if n_pairs < MIN_STANDING_PAIRS:
        return "too few"
    if lo > 0:
        return "yes"
    if hi < 0:
        return "no"
    return "within noise"


def standing_paired(
    seed_auc: Iterable[Mapping[str, Any]],
    nominal: Iterable[Mapping[str, Any]],
    pairs: Sequence[tuple[str, str]],
    threshold: float,
    max_reward: float,
    n_resamples: int = 10_000,
    seed: int = 0,
    param_order: Sequence[str] = (),
) -> list[dict[str, Any]]:
    """Paired differences on the seeds where both policies stand (see the module docstring).

    :param seed_auc: per-seed Robust-AUC rows (:func:`~sb3_uduc.evaluation.aggregate.seed_auc_table`)
    :param nominal: per training cell nominal rows (:func:`~sb3_uduc.evaluation.aggregate.nominal_table`)
    :param pairs: ``(algo, baseline)`` pairs
    :param threshold: the nominal median return a policy needs to count as standing
    :param max_reward: the task's maximum episode reward (Robust-AUC is normalized by it)
    :param n_resamples: bootstrap resamples
    :param seed: bootstrap seed
    :param param_order: output order of the parameters
    :return: one row per ``(algo, baseline, param)`` with :data:`STANDING_FIELDS`
    """
    seed_auc = list(seed_auc)
    nan = float("nan")
    median = {(str(r["algo"]), int(r["seed"])): float(r["median"]) for r in nominal}
    out = []
    for algo, baseline in pairs:
        stands = {
            a: {s for (b, s), m in median.items() if b == a and m >= threshold} for a in (algo, baseline)
        }
        both = stands[algo] & stands[baseline]
        rows = [r for r in seed_auc if r["algo"] in (algo, baseline) and int(r["seed"]) in both]
        rel = [
            {**r, "robust_auc": float(r["robust_auc"]) * max_reward / median[(r["algo"], int(r["seed"]))]}
            for r in rows
        ]
        raw = {x["param"]: x for x in paired_differences(rows, baseline, n_resamples, seed, algos=[algo])}
        normed = {x["param"]: x for x in paired_differences(rel, baseline, n_resamples, seed, algos=[algo])}
        params = list(dict.fromkeys(str(r["param"]) for r in seed_auc if r["algo"] == algo))
        params.sort(key=lambda p: param_order.index(p) if p in param_order else len(param_order))
        for param in params:
            x = raw.get(param, {"param": param, "n_pairs": 0, "diff_mean": nan, "ci_lo": nan, "ci_hi": nan})
            n = normed.get(param, x)
            out.append(
                {
                    "algo": algo,
                    "baseline": baseline,
                    "param": x["param"],
                    "threshold": float(threshold),
                    "n_standing_algo": len(stands[algo]),
                    "n_standing_baseline": len(stands[baseline]),
                    "n_pairs": x["n_pairs"],
                    "diff_mean": x["diff_mean"],
                    "ci_lo": x["ci_lo"],
                    "ci_hi": x["ci_hi"],
                    "rel_diff_mean": n["diff_mean"],
                    "rel_ci_lo": n["ci_lo"],
                    "rel_ci_hi": n["ci_hi"],
                    "answer": _answer(int(x["n_pairs"]), float(x["ci_lo"]), float(x["ci_hi"])),
                }
            )
    return out
