"""A gymnasium environment backed by a learned probabilistic ensemble (MBPO's "model env").

:class:`ModelEnv` steps a whole batch of rollouts with one ensemble forward pass per step
(:meth:`~sb3_uduc.dynamics.ProbabilisticEnsemble.predict` computes only the chosen member of each row,
rows grouped by member), picks a random member per row at every step (trajectory sampling, paper
Section 2), predicts next observation and reward, and ends rows through a termination function and a
horizon. Rows whose prediction is not finite (NaN/inf) are cut and counted, never returned; so are rows
whose prediction falls outside optional :class:`PredictionBounds` (the range of the real data with a margin),
so that a finite but absurd prediction (a reward of 1e38) never reaches SAC's buffer.

Actions: the ensemble is trained on SB3's replay buffer, whose actions are scaled to ``[-1, 1]``; so the
tensor API (:meth:`ModelEnv.step_tensors`, :meth:`ModelEnv.rollout`) takes SCALED actions, while the
gymnasium API (:meth:`ModelEnv.step`) takes actions in the env's own units and scales them, like the real env.

Modules: :mod:`~sb3_uduc.model_env.bounds` (:class:`PredictionBounds`), :mod:`~sb3_uduc.model_env.rollout_batch`
(:class:`RolloutBatch`) and :mod:`~sb3_uduc.model_env.model_env` (:class:`ModelEnv`).
"""

from __future__ import annotations

from sb3_uduc.model_env.bounds import PredictionBounds
from sb3_uduc.model_env.model_env import ModelEnv, PolicyFn, RewardFn, TerminationFn
from sb3_uduc.model_env.rollout_batch import RolloutBatch

__all__ = ["ModelEnv", "PolicyFn", "PredictionBounds", "RewardFn", "RolloutBatch", "TerminationFn"]
