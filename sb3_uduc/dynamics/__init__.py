"""Dynamics models: the vectorized probabilistic ensemble, its losses (NLL, L2, FDIV, UDUC) and trainer.

The losses are objects (:class:`NLL`, :class:`L2`, :class:`FDIV`, :class:`UDUC`, registered by name in
:data:`LOSSES`; :func:`build_loss` makes one from the flat options ``loss="uduc", reg_coef=..., uduc_tau=...``).
The training loop (:mod:`~sb3_uduc.dynamics.epoch_loop`) is typed against :class:`TrainableEnsemble`. The
cart-pole study's physics-parameter ensemble, which takes the same loss objects and the same loop, is a tool of
that study: :mod:`sb3_uduc.control.physics_ensemble` and :mod:`sb3_uduc.control.physics_trainer` (the lab;
nothing of the library imports them).
"""

from __future__ import annotations

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.epoch_loop import TrainableEnsemble
from sb3_uduc.dynamics.losses import (
    FALLBACK_REG_COEF,
    FDIV,
    L2,
    LOSS_NAMES,
    LOSSES,
    NLL,
    UDUC,
    Loss,
    LossModel,
    LossSettingError,
    LossTerms,
    fdiv_regularizer,
    gaussian_nll,
    l2_penalty,
    loss_class,
    uduc_loss,
)
from sb3_uduc.dynamics.objective import build_loss
from sb3_uduc.dynamics.trainer import EnsembleTrainer, NonFiniteLossError

__all__ = [
    "FALLBACK_REG_COEF",
    "FDIV",
    "L2",
    "LOSSES",
    "LOSS_NAMES",
    "NLL",
    "UDUC",
    "EnsembleTrainer",
    "Loss",
    "LossModel",
    "LossSettingError",
    "LossTerms",
    "NonFiniteLossError",
    "ProbabilisticEnsemble",
    "TrainableEnsemble",
    "build_loss",
    "fdiv_regularizer",
    "gaussian_nll",
    "l2_penalty",
    "loss_class",
    "uduc_loss",
]
