"""Model-predictive controllers driven by learned ensembles (CEM-MPC of the paper's Algorithm 2)."""

from __future__ import annotations

from sb3_uduc.control.cem import CEMPlanner

__all__ = ["CEMPlanner"]
