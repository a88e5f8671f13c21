"""The model-level robustness check and the paper's coefficient-tuning protocol.

:mod:`~sb3_uduc.model_check.check` fits ensembles with several loss settings on the same transitions and
scores them (:mod:`~sb3_uduc.model_check.metrics`) on held-out nominal and perturbed sets; the
``model-check`` command (:mod:`~sb3_uduc.model_check.cli`) runs it from a saved policy, and
:mod:`~sb3_uduc.model_check.tune` automates the paper's protocol for the regularization coefficients.
See docs/model_check.md.
"""

from sb3_uduc.model_check.check import FitSettings, LossSetting, fit_ensemble, parse_setting, run_check
from sb3_uduc.model_check.data import Transitions, collect_transitions, policy_from_zip
from sb3_uduc.model_check.metrics import METRICS, ensemble_metrics

__all__ = [
    "METRICS",
    "FitSettings",
    "LossSetting",
    "Transitions",
    "collect_transitions",
    "ensemble_metrics",
    "fit_ensemble",
    "parse_setting",
    "policy_from_zip",
    "run_check",
]
