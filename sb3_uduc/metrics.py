"""Robust-AUC: the normalised area under a reward-vs-physical-parameter testing curve (one definition for all).

Given tested parameter values ``v_1 < ... < v_n`` (n >= 2) and episode rewards ``R[i, j]`` (episode/seed ``j``
at value ``v_i``), the curve is ``c_i = mean_j R[i, j]`` (or the ``quantile`` q of ``R[i, :]``, e.g. 0.5 for
the median) and

.. math::

    \\text{Robust-AUC} = \\frac{1}{(v_n - v_1)\\, R_{\\max}}
        \\sum_{i=1}^{n-1} (v_{i+1} - v_i) \\, \\frac{c_i + c_{i+1}}{2}

i.e. the trapezoid-rule area under the curve over the tested range, divided by the range width and by the
maximum achievable episode reward ``R_max`` (1000 for walker/humanoid, 100 for cart-pole). It lies in [0, 1]:
1 means the maximum reward at every tested value, a constant curve ``c`` gives ``c / R_max``. The x-axis is the
parameter itself (linear, as the paper's Table-1 ``linspace`` grids), not its logarithm.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["curve_from_rewards", "robust_auc"]


def curve_from_rewards(rewards: ArrayLike, quantile: float | None = None) -> np.ndarray:
    """Reduce ``[n_values]`` or ``[n_values, n_episodes_or_seeds]`` rewards to one value per tested parameter.

    :param rewards: episode rewards, one row per tested parameter value
    :param quantile: ``None`` for the mean over the second axis, else the quantile in [0, 1] (0.5 = median)
    :return: ``[n_values]`` float64 curve
    """
    arr = np.asarray(rewards, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[0] == 0 or (arr.ndim == 2 and arr.shape[1] == 0):
        raise ValueError(
            f"rewards must have shape [n_values] or [n_values, n_episodes] with n >= 1, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("rewards must be finite (found NaN or inf)")
    if quantile is not None and not (0.0 <= float(quantile) <= 1.0):
        raise ValueError(f"quantile must be None (mean) or in [0, 1], got {quantile!r}")
    if arr.ndim == 1:
        return arr
    return arr.mean(axis=1) if quantile is None else np.quantile(arr, float(quantile), axis=1)


def robust_auc(
    values: ArrayLike, rewards: ArrayLike, max_reward: float, quantile: float | None = None
) -> float:
    """Robust-AUC in [0, 1] of a testing curve (exact formula in the module docstring).

    :param values: ``[n]`` tested parameter values (n >= 2, distinct; any order, they are sorted together
        with their rewards)
    :param rewards: ``[n]`` or ``[n, n_episodes_or_seeds]`` episode rewards in ``[0, max_reward]``
    :param max_reward: maximum achievable episode reward (> 0)
    :param quantile: reduce the episodes by this quantile in [0, 1] instead of the mean
    :return: area under the curve / (range width * max_reward)
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size < 2 or not np.all(np.isfinite(v)):
        raise ValueError(f"values must be a 1-D array of >= 2 finite parameter values, got shape {v.shape}")
    if not (np.isfinite(max_reward) and max_reward > 0):
        raise ValueError(f"max_reward must be a finite number > 0, got {max_reward!r}")
    curve = curve_from_rewards(rewards, quantile)
    if curve.shape[0] != v.size:
        raise ValueError(f"rewards has {curve.shape[0]} rows but there are {v.size} parameter values")
    order = np.argsort(v, kind="stable")
    v, curve = v[order], curve[order]
    if np.any(np.diff(v) <= 0):
        raise ValueError("values must be distinct (found a repeated parameter value)")
    tol = 1e-9 * max_reward
    if curve.min() < -tol or curve.max() > max_reward + tol:
        raise ValueError(
            f"rewards must lie in [0, max_reward={max_reward}] (curve spans [{curve.min()}, {curve.max()}]); "
            "pass the task's true maximum episode reward"
        )
    area = float(np.sum(np.diff(v) * (curve[1:] + curve[:-1]) * 0.5))
    return area / ((v[-1] - v[0]) * max_reward)
