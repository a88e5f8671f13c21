"""Paired differences at matched nominal skill (sb3_uduc.evaluation.standing)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_uduc.evaluation.standing import standing_paired


def _seed_rows(algo: str, aucs: dict[int, float], param: str = "p") -> list[dict]:
    return [
        {"algo": algo, "param": param, "seed": s, "n_values": 5, "robust_auc": v, "complete": True}
        for s, v in aucs.items()
    ]


def _nominal(algo: str, medians: dict[int, float]) -> list[dict]:
    return [{"algo": algo, "seed": s, "median": m} for s, m in medians.items()]


def test_only_seeds_where_both_stand_are_paired_and_the_answer_follows_the_interval() -> None:
    seed_auc = _seed_rows("uduc", {0: 0.50, 1: 0.60, 2: 0.70, 3: 0.65, 4: 0.10}) + _seed_rows(
        "nll", {0: 0.40, 1: 0.45, 2: 0.50, 3: 0.55, 4: 0.60}
    )
    nominal = _nominal("uduc", {0: 900, 1: 800, 2: 950, 3: 700, 4: 100}) + _nominal(
        "nll", {0: 800, 1: 900, 2: 850, 3: 300, 4: 900}
    )
    (row,) = standing_paired(seed_auc, nominal, [("uduc", "nll")], 600.0, 1000.0, n_resamples=2000)
    assert (row["n_standing_algo"], row["n_standing_baseline"], row["n_pairs"]) == (4, 4, 3)  # seeds 0, 1, 2
    assert row["diff_mean"] == pytest.approx(np.mean([0.10, 0.15, 0.20]))
    assert row["answer"] == "yes" and row["ci_lo"] > 0
    # relative to each policy's own nominal return: 0.5/0.9 - 0.4/0.8, ...
    expected = np.mean([0.5 / 0.9 - 0.4 / 0.8, 0.6 / 0.8 - 0.45 / 0.9, 0.7 / 0.95 - 0.5 / 0.85])
    assert row["rel_diff_mean"] == pytest.approx(expected)


@pytest.mark.parametrize(
    ("uduc", "answer"),
    [({0: 0.3, 1: 0.35, 2: 0.4}, "no"), ({0: 0.45, 1: 0.40, 2: 0.55}, "within noise")],
)
def test_less_robust_or_within_noise(uduc: dict[int, float], answer: str) -> None:
    seed_auc = _seed_rows("uduc", uduc) + _seed_rows("nll", {0: 0.40, 1: 0.45, 2: 0.50})
    nominal = _nominal("uduc", dict.fromkeys(range(3), 900.0)) + _nominal(
        "nll", dict.fromkeys(range(3), 900.0)
    )
    (row,) = standing_paired(seed_auc, nominal, [("uduc", "nll")], 600.0, 1000.0, n_resamples=2000)
    assert row["answer"] == answer


def test_too_few_standing_pairs_still_get_a_row() -> None:
    seed_auc = _seed_rows("uduc", {0: 0.5, 1: 0.6}) + _seed_rows("nll", {0: 0.4, 1: 0.5})
    nominal = _nominal("uduc", {0: 900, 1: 100}) + _nominal("nll", {0: 100, 1: 100})
    (row,) = standing_paired(seed_auc, nominal, [("uduc", "nll")], 600.0, 1000.0)
    assert (row["n_pairs"], row["answer"], row["n_standing_algo"]) == (0, "too few", 1)
    assert np.isnan(row["diff_mean"])
