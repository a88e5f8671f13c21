"""The bounds a model prediction must stay inside: :class:`PredictionBounds` (the range of the real data with a
margin); :class:`~sb3_uduc.model_env.model_env.ModelEnv` cuts the rows outside them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PredictionBounds"]


@dataclass
class PredictionBounds:
    """Per-dimension bounds on predicted next observations and rewards; rows outside are cut.

    :param obs_low: ``[obs_dim]`` lowest accepted next observation
    :param obs_high: ``[obs_dim]`` highest accepted next observation
    :param reward_low: lowest accepted reward
    :param reward_high: highest accepted reward
    """

    obs_low: np.ndarray
    obs_high: np.ndarray
    reward_low: float
    reward_high: float

    @classmethod
    def from_data(cls, observations: np.ndarray, rewards: np.ndarray, margin: float) -> PredictionBounds:
        """The range of the data, widened on each side by ``margin`` times its width.

        A dimension whose data is constant gets a width of ``1e-3 * (1 + |value|)``, so that tiny
        deviations of a constant observation are not cut.

        :param observations: ``[K, obs_dim]`` observed (next) observations
        :param rewards: ``[K]`` observed rewards
        :param margin: fraction of the width added below the minimum and above the maximum (>= 0)
        :return: the bounds
        """
        if not margin >= 0.0:
            raise ValueError(f"the bounds margin must be >= 0, got {margin!r}")
        obs = np.asarray(observations, dtype=np.float64).reshape(len(observations), -1)
        rew = np.asarray(rewards, dtype=np.float64).reshape(-1)
        if len(obs) == 0 or len(rew) == 0:
            raise ValueError("PredictionBounds.from_data needs at least one row of data")

        def widen(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            width = np.maximum(hi - lo, 1e-3 * (1.0 + np.maximum(np.abs(lo), np.abs(hi))))
            return lo - margin * width, hi + margin * width

        o_lo, o_hi = widen(obs.min(axis=0), obs.max(axis=0))
        r_lo, r_hi = widen(np.array([rew.min()]), np.array([rew.max()]))
        return cls(o_lo.astype(np.float32), o_hi.astype(np.float32), float(r_lo[0]), float(r_hi[0]))
