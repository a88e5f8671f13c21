"""The result of a batched model rollout: :class:`RolloutBatch` (its valid transitions and what was cut)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RolloutBatch"]


@dataclass
class RolloutBatch:
    """Valid transitions of a batched model rollout (numpy, ready for ``ModelReplayBuffer.add_batch``).

    :param obs: ``[M, obs_dim]`` observations
    :param actions: ``[M, act_dim]`` scaled actions
    :param next_obs: ``[M, obs_dim]`` predicted next observations (all finite)
    :param rewards: ``[M]`` predicted rewards (all finite)
    :param dones: ``[M]`` 1.0 where the termination function fired
    :param num_starts: number of start states
    :param num_steps: steps actually taken (``<= horizon``; stops early once every row has ended)
    :param num_nonfinite: rows cut because their prediction was NaN/inf
    :param num_terminated: rows ended by the termination function
    :param num_out_of_range: rows cut because their (finite) prediction was outside the bounds
    """

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    num_starts: int
    num_steps: int
    num_nonfinite: int
    num_terminated: int
    num_out_of_range: int = 0

    def __len__(self) -> int:
        return len(self.obs)

    @property
    def mean_length(self) -> float:
        """Average number of valid steps per start state."""
        return len(self.obs) / max(self.num_starts, 1)
