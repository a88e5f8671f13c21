"""The Robust-AUC metric, kept at its documented path: it lives in the library, :mod:`sb3_uduc.metrics`."""

from __future__ import annotations

from sb3_uduc.metrics import curve_from_rewards, robust_auc

__all__ = ["curve_from_rewards", "robust_auc"]
