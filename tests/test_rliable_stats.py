"""The rliable aggregate of the sweep (sb3_uduc.evaluation.rliable_stats; the [stats] extra: make test-stats)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sb3_uduc.evaluation import rliable_stats
from sb3_uduc.evaluation.rliable_stats import score_matrices

STUDY = Path(__file__).resolve().parents[1] / "docs" / "results" / "study-walker_stand"


def _rows(algo: str, values: dict[int, list[float]], params=("a", "b", "c")) -> list[dict]:
    return [
        {"algo": algo, "param": p, "seed": s, "robust_auc": v, "complete": True}
        for s, vs in values.items()
        for p, v in zip(params, vs, strict=True)
    ]


def test_score_matrices_keep_complete_seeds_and_shared_columns() -> None:
    rows = _rows("x", {0: [0.1, 0.2, 0.3], 1: [0.4, 0.5, 0.6]}) + _rows(
        "y", {0: [0.7, 0.8]}, params=("a", "b")
    )
    rows.append({"algo": "x", "param": "a", "seed": 2, "robust_auc": 0.9, "complete": "false"})
    matrices, columns = score_matrices(rows, ["x", "y"])
    assert columns == [("", "a"), ("", "b")]  # 'c' is not measured for y
    np.testing.assert_array_equal(matrices["x"], [[0.1, 0.2], [0.4, 0.5]])  # seed 2 is incomplete
    np.testing.assert_array_equal(matrices["y"], [[0.7, 0.8]])
    with pytest.raises(ValueError, match=r"\['z'\]"):
        score_matrices(rows, ["x", "z"])


def test_without_rliable_the_cli_says_which_extra(monkeypatch, capsys, tmp_path) -> None:
    monkeypatch.setattr(rliable_stats, "rliable_available", lambda: False)
    assert rliable_stats.main([str(STUDY), "--out", str(tmp_path / "o")]) == 2
    assert "[stats]" in capsys.readouterr().out
    assert not (tmp_path / "o").exists()


def test_aggregates_are_right_and_deterministic() -> None:
    pytest.importorskip("rliable")
    from scipy.stats import trim_mean

    rng = np.random.default_rng(0)
    good, bad = rng.uniform(0.6, 0.9, (5, 4)), rng.uniform(0.1, 0.4, (5, 4))
    rows = rliable_stats.aggregate_rows({"good": good, "bad": bad}, [("good", "bad")], reps=500, seed=3)
    again = rliable_stats.aggregate_rows({"good": good, "bad": bad}, [("good", "bad")], reps=500, seed=3)
    assert rows == again
    by = {(r["algo"], r["statistic"]): r for r in rows}
    assert by["good", "iqm"]["value"] == pytest.approx(trim_mean(good.ravel(), 0.25), abs=1e-4)
    assert by["good", "mean"]["value"] == pytest.approx(good.mean(), abs=1e-4)
    assert by["good", "iqm"]["ci_low"] <= by["good", "iqm"]["value"] <= by["good", "iqm"]["ci_high"]
    assert (
        by["good", "probability_of_improvement"]["value"] == 1.0
    )  # every run of good beats every run of bad
    assert by["good", "iqm"]["runs"] == 5 and by["good", "iqm"]["columns"] == 4


def test_the_cli_aggregates_a_committed_study(tmp_path) -> None:
    pytest.importorskip("rliable")
    assert rliable_stats.main([str(STUDY), "--reps", "200", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "rliable.csv").read_text().splitlines()
    assert text[0] == ",".join(rliable_stats.RLIABLE_FIELDS)
    assert any(line.startswith("uduc,nll,probability_of_improvement,") for line in text)
    assert (tmp_path / "performance_profile.png").stat().st_size > 0
