"""Robust-AUC: the shared normalised-area definition (sb3_uduc.evaluation.robust_auc)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_uduc.evaluation.robust_auc import curve_from_rewards, robust_auc


@pytest.mark.parametrize("c", [0.0, 25.0, 100.0])
def test_constant_curve_gives_its_normalised_value(c: float) -> None:
    values = np.linspace(0.05, 10.0, 20)
    assert robust_auc(values, np.full(20, c), max_reward=100.0) == pytest.approx(c / 100.0)


def test_linear_curve_has_known_area() -> None:
    values = np.linspace(0.3, 3.0, 7)
    rewards = 1000.0 * (values - 0.3) / 2.7  # 0 -> max linearly: area = half the box
    assert robust_auc(values, rewards, max_reward=1000.0) == pytest.approx(0.5)


def test_non_uniform_spacing_uses_the_trapezoid_rule() -> None:
    # trapezoids: [0,1] avg 50 -> 50 ; [1,4] avg 25 -> 75 ; total 125 over width 4, max 100
    assert robust_auc([0.0, 1.0, 4.0], [100.0, 0.0, 50.0], 100.0) == pytest.approx(125.0 / 400.0)


def test_values_are_sorted_with_their_rewards() -> None:
    a = robust_auc([0.0, 1.0, 4.0], [100.0, 0.0, 50.0], 100.0)
    b = robust_auc([4.0, 0.0, 1.0], [50.0, 100.0, 0.0], 100.0)
    assert a == pytest.approx(b)


def test_episode_axis_is_reduced_by_mean_or_quantile() -> None:
    rewards = np.array([[0.0, 10.0, 100.0], [0.0, 10.0, 100.0]])
    assert robust_auc([1.0, 2.0], rewards, 100.0) == pytest.approx(110.0 / 300.0)
    assert robust_auc([1.0, 2.0], rewards, 100.0, quantile=0.5) == pytest.approx(0.1)
    np.testing.assert_allclose(curve_from_rewards(rewards, quantile=0.0), [0.0, 0.0])


def test_result_lies_in_unit_interval_for_random_curves() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        values = np.sort(rng.uniform(0, 5, size=6)) + np.arange(6)
        auc = robust_auc(values, rng.uniform(0, 100, size=(6, 4)), 100.0)
        assert 0.0 <= auc <= 1.0


@pytest.mark.parametrize(
    ("values", "rewards", "max_reward", "quantile", "match"),
    [
        ([1.0], [1.0], 100.0, None, ">= 2"),
        ([1.0, 2.0], [1.0, 2.0, 3.0], 100.0, None, "rows"),
        ([1.0, 1.0], [1.0, 2.0], 100.0, None, "distinct"),
        ([1.0, 2.0], [1.0, 101.0], 100.0, None, r"\[0, max_reward"),
        ([1.0, 2.0], [-1.0, 1.0], 100.0, None, r"\[0, max_reward"),
        ([1.0, 2.0], [1.0, 2.0], 0.0, None, "max_reward"),
        ([1.0, 2.0], [1.0, 2.0], 100.0, 1.5, "quantile"),
        ([1.0, 2.0], [np.nan, 2.0], 100.0, None, "finite"),
        ([1.0, np.inf], [1.0, 2.0], 100.0, None, "finite"),
    ],
)
def test_bad_input_raises_one_clear_error(values, rewards, max_reward, quantile, match) -> None:
    with pytest.raises(ValueError, match=match):
        robust_auc(values, rewards, max_reward, quantile=quantile)
