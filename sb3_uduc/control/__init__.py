"""The cart-pole study's model-predictive control (the lab): CEM-MPC of the paper's Algorithm 2 driven by learned
ensembles (:mod:`~sb3_uduc.control.cem`), and the physics-parameter ensemble it plans with and its trainer
(:mod:`~sb3_uduc.control.physics_ensemble`, :mod:`~sb3_uduc.control.physics_trainer`; not imported here)."""

from __future__ import annotations

from sb3_uduc.control.cem import CEMPlanner

__all__ = ["CEMPlanner"]
