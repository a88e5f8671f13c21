"""Dynamics models: the vectorized probabilistic ensemble, its losses (NLL, L2, FDIV, UDUC) and trainer.

The cart-pole study's physics-parameter ensemble lives beside them in
:mod:`sb3_uduc.dynamics.physics_ensemble` and :mod:`sb3_uduc.dynamics.physics_trainer` (not imported here).
"""

from __future__ import annotations

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.losses import LOSS_NAMES, fdiv_regularizer, gaussian_nll, l2_penalty, uduc_loss
from sb3_uduc.dynamics.reg_coef import DEFAULT_REG_COEF, FALLBACK_REG_COEF, default_reg_coef
from sb3_uduc.dynamics.trainer import EnsembleTrainer, NonFiniteLossError

__all__ = [
    "DEFAULT_REG_COEF",
    "FALLBACK_REG_COEF",
    "LOSS_NAMES",
    "EnsembleTrainer",
    "NonFiniteLossError",
    "ProbabilisticEnsemble",
    "default_reg_coef",
    "fdiv_regularizer",
    "gaussian_nll",
    "l2_penalty",
    "uduc_loss",
]
