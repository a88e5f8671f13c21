"""Robustness evaluation: Robust-AUC (``robust_auc``) and the train-on-nominal / test-on-perturbed sweep."""
