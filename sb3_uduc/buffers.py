"""Replay buffers of the model-based learners (:mod:`sb3_uduc.model_based`): the synthetic buffer, mixed sampling.

MBPO keeps two datasets (paper Algorithm 1/3): ``D_env`` (real transitions, SB3's own
``replay_buffer``) and ``D_model`` (model rollouts). Synthetic data lives in a
:class:`ModelReplayBuffer` -- an SB3 :class:`~stable_baselines3.common.buffers.ReplayBuffer` with a
vectorized batch write and a resize that keeps the newest data -- and never enters the real buffer.
:class:`MixedReplaySampler` is the object SAC's ``train()`` samples from: each batch takes
``int(real_ratio * batch_size)`` rows from the real buffer and the rest from the synthetic one.

Conventions are SB3's: observations raw (unnormalized), actions scaled to ``[-1, 1]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

__all__ = [
    "MixedReplaySampler",
    "ModelReplayBuffer",
    "buffer_transitions",
    "sample_observations",
    "with_discounts",
]


class ModelReplayBuffer(ReplayBuffer):
    """SB3 replay buffer for synthetic (model-generated) transitions.

    A plain :class:`~stable_baselines3.common.buffers.ReplayBuffer` (``n_envs=1``, no timeout handling:
    model rollouts end by termination -- stored as ``done=1`` -- or by the rollout length, which is not
    a terminal state and is stored as ``done=0``), plus :meth:`add_batch` (one vectorized write, no
    per-row ``add``) and :meth:`resize` (MBPO resizes ``D_model`` when the rollout length changes).

    :param buffer_size: capacity in transitions
    :param observation_space: observation space
    :param action_space: action space (actions are stored scaled to ``[-1, 1]``)
    :param device: torch device of the sampled tensors
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
    ) -> None:
        if int(buffer_size) < 1:
            raise ValueError(f"buffer_size must be >= 1, got {buffer_size!r}")
        super().__init__(
            int(buffer_size),
            observation_space,
            action_space,
            device=device,
            n_envs=1,
            optimize_memory_usage=False,
            handle_timeout_termination=False,
        )
        #: total number of transitions ever written (including overwritten ones)
        self.n_added = 0

    def add_batch(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        dones: np.ndarray,
    ) -> None:
        """Write ``N`` transitions at once (ring buffer: the oldest are overwritten when full).

        :param obs: ``[N, *obs_shape]`` raw observations
        :param next_obs: ``[N, *obs_shape]`` raw next observations
        :param actions: ``[N, action_dim]`` actions scaled to ``[-1, 1]``
        :param rewards: ``[N]`` rewards
        :param dones: ``[N]`` termination flags (1 = terminal state, no bootstrap)
        """
        n = len(obs)
        for name, arr, shape in (
            ("obs", obs, (n, *self.obs_shape)),
            ("next_obs", next_obs, (n, *self.obs_shape)),
            ("actions", actions, (n, self.action_dim)),
            ("rewards", rewards, (n,)),
            ("dones", dones, (n,)),
        ):
            if tuple(np.shape(arr)) != shape:
                raise ValueError(f"add_batch: {name} must have shape {shape}, got {tuple(np.shape(arr))}")
        if n == 0:
            return
        if n > self.buffer_size:  # only the newest `buffer_size` rows can survive
            obs, next_obs, actions = (
                obs[-self.buffer_size :],
                next_obs[-self.buffer_size :],
                actions[-self.buffer_size :],
            )
            rewards, dones = rewards[-self.buffer_size :], dones[-self.buffer_size :]
            self.n_added += n - self.buffer_size
            n = self.buffer_size
        idx = (self.pos + np.arange(n)) % self.buffer_size
        self.observations[idx, 0] = obs
        self.next_observations[idx, 0] = next_obs
        self.actions[idx, 0] = actions
        self.rewards[idx, 0] = rewards
        self.dones[idx, 0] = dones
        self.n_added += n
        if self.pos + n >= self.buffer_size:
            self.full = True
        self.pos = int((self.pos + n) % self.buffer_size)

    def resize(self, buffer_size: int) -> None:
        """Change the capacity in place, keeping the newest ``min(size(), buffer_size)`` transitions.

        :param buffer_size: new capacity in transitions
        """
        buffer_size = int(buffer_size)
        if buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {buffer_size!r}")
        if buffer_size == self.buffer_size:
            return
        data = buffer_transitions(self)
        keep = min(len(data["obs"]), buffer_size)
        data = {k: v[len(v) - keep :] for k, v in data.items()}
        self.buffer_size = buffer_size
        self.observations = np.zeros((buffer_size, 1, *self.obs_shape), dtype=self.observations.dtype)
        self.next_observations = np.zeros(
            (buffer_size, 1, *self.obs_shape), dtype=self.next_observations.dtype
        )
        self.actions = np.zeros((buffer_size, 1, self.action_dim), dtype=self.actions.dtype)
        self.rewards = np.zeros((buffer_size, 1), dtype=np.float32)
        self.dones = np.zeros((buffer_size, 1), dtype=np.float32)
        self.timeouts = np.zeros((buffer_size, 1), dtype=np.float32)
        self.pos, self.full = 0, False
        n_added = self.n_added
        self.add_batch(data["obs"], data["next_obs"], data["actions"], data["rewards"], data["dones"])
        self.n_added = n_added


def _valid_slots(buffer: ReplayBuffer) -> np.ndarray:
    """Time indices of the stored transitions, oldest first."""
    if buffer.full:
        return (buffer.pos + np.arange(buffer.buffer_size)) % buffer.buffer_size
    return np.arange(buffer.pos)


def buffer_transitions(buffer: ReplayBuffer) -> dict[str, np.ndarray]:
    """All stored transitions of an SB3 replay buffer, flattened over envs, oldest first (copies).

    :param buffer: an SB3 :class:`~stable_baselines3.common.buffers.ReplayBuffer` (not memory-optimized)
    :return: dict with ``obs``, ``next_obs`` ``[N, *obs_shape]``, ``actions`` ``[N, action_dim]``,
        ``rewards`` and ``dones`` ``[N]`` (``dones`` already excludes time-limit truncations, as SB3's
        sampling does)
    """
    if buffer.optimize_memory_usage:
        raise ValueError("buffer_transitions does not support optimize_memory_usage=True buffers")
    t = _valid_slots(buffer)
    dones = buffer.dones[t] * (1.0 - buffer.timeouts[t])

    def flat(arr: np.ndarray) -> np.ndarray:
        return arr.reshape(-1, *arr.shape[2:])

    return {
        "obs": flat(buffer.observations[t]),
        "next_obs": flat(buffer.next_observations[t]),
        "actions": flat(buffer.actions[t]),
        "rewards": buffer.rewards[t].reshape(-1),
        "dones": dones.reshape(-1),
    }


def sample_observations(buffer: ReplayBuffer, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """Draw ``n`` stored observations uniformly (with replacement): the start states of model rollouts.

    :param buffer: an SB3 replay buffer holding at least one transition
    :param n: number of observations
    :param rng: numpy generator (default: SB3's convention, the global ``np.random`` state)
    :return: ``[n, *obs_shape]`` raw observations (a copy)
    """
    size = buffer.size()
    if size == 0:
        raise ValueError("cannot sample start states from an empty replay buffer")
    randint = np.random.randint if rng is None else rng.integers
    t = randint(0, size, size=n)  # when full, every slot is valid; otherwise slots [0, pos)
    env_idx = randint(0, buffer.n_envs, size=n)
    return np.array(buffer.observations[t, env_idx])


class MixedReplaySampler:
    """What SAC samples from during :meth:`SACWithModel.train`: real and synthetic data in a fixed ratio.

    ``sample(batch_size)`` draws ``n_real = int(real_ratio * batch_size)`` transitions from the real
    buffer and ``batch_size - n_real`` from the synthetic buffer (MBPO's convention, floor), then
    concatenates them (real rows first). While the synthetic buffer is empty every row is real. Any
    algorithm whose ``train()`` calls ``self.replay_buffer.sample(batch_size, env=...)`` can use it.

    With an n-step real buffer (SB3's ``NStepReplayBuffer``: ``n_steps > 1``) the real rows carry their
    bootstrap ``discounts`` (``gamma ** k``, k <= n); the synthetic rows are one-step model transitions, so
    their discount is ``gamma`` (given as ``gamma``): each row's TD target is then its own k-step target.

    :param real_buffer: the algorithm's real replay buffer (``D_env``)
    :param synthetic_buffer: the model buffer (``D_model``)
    :param real_ratio: fraction of each batch drawn from the real buffer, in ``[0, 1]``
    :param gamma: the one-step discount of the synthetic rows when the real rows carry ``discounts``
        (``None``: mixing n-step real rows with synthetic rows is an error)
    """

    def __init__(
        self,
        real_buffer: ReplayBuffer,
        synthetic_buffer: ReplayBuffer,
        real_ratio: float,
        gamma: float | None = None,
    ) -> None:
        if not 0.0 <= float(real_ratio) <= 1.0:
            raise ValueError(f"real_ratio must be in [0, 1], got {real_ratio!r}")
        self.real_buffer = real_buffer
        self.synthetic_buffer = synthetic_buffer
        self.real_ratio = float(real_ratio)
        self.gamma = None if gamma is None else float(gamma)
        #: rows drawn from each buffer by the last :meth:`sample`
        self.last_counts: tuple[int, int] = (0, 0)

    def split(self, batch_size: int) -> tuple[int, int]:
        """How many rows of a batch come from each buffer right now.

        :param batch_size: batch size
        :return: ``(n_real, n_synthetic)``
        """
        if self.synthetic_buffer.size() == 0:
            return batch_size, 0
        if self.real_buffer.size() == 0:
            return 0, batch_size
        n_real = int(self.real_ratio * batch_size)
        return n_real, batch_size - n_real

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        """Sample a mixed batch.

        :param batch_size: number of transitions
        :param env: the ``VecNormalize`` wrapper, if any (normalizes observations/rewards of both parts)
        :return: SB3 ``ReplayBufferSamples`` with ``batch_size`` rows (real rows first)
        """
        n_real, n_syn = self.split(batch_size)
        self.last_counts = (n_real, n_syn)
        parts = []
        if n_real > 0:
            parts.append(self.real_buffer.sample(n_real, env=env))
        if n_syn > 0:
            parts.append(self.synthetic_buffer.sample(n_syn, env=env))
        if len(parts) == 1:
            return parts[0]
        if self.gamma is not None and parts[0].discounts is not None and parts[1].discounts is None:
            parts[1] = with_discounts(parts[1], self.gamma)
        return concat_samples(parts)

    def size(self) -> int:
        """:return: number of transitions available (real + synthetic)"""
        return self.real_buffer.size() + self.synthetic_buffer.size()

    def __getattr__(self, name: str) -> Any:
        # Anything else (e.g. ``device``, ``n_envs``) is the real buffer's.
        if name in {"real_buffer", "synthetic_buffer"}:
            raise AttributeError(name)
        return getattr(self.real_buffer, name)


def with_discounts(samples: ReplayBufferSamples, gamma: float) -> ReplayBufferSamples:
    """One-step samples with their bootstrap discount made explicit (``discounts = gamma`` per row).

    :param samples: samples without ``discounts``
    :param gamma: the discount factor
    :return: the same samples with ``discounts`` of shape ``[batch, 1]``
    """
    discounts = th.full_like(samples.rewards, float(gamma))
    return samples._replace(discounts=discounts)


def concat_samples(parts: list[ReplayBufferSamples]) -> ReplayBufferSamples:
    """Concatenate SB3 replay samples along the batch axis.

    ``discounts`` (n-step buffers) is kept only when every part has it; mixing parts with and without
    it is rejected (the missing discounts cannot be inferred here: see :func:`with_discounts`).

    :param parts: samples to join
    :return: one ``ReplayBufferSamples``
    """
    has_disc = [p.discounts is not None for p in parts]
    if any(has_disc) and not all(has_disc):
        raise ValueError("cannot mix n-step samples (with discounts) and 1-step samples")

    def cat(name: str) -> th.Tensor:
        return th.cat([getattr(p, name) for p in parts], dim=0)

    return ReplayBufferSamples(
        observations=cat("observations"),
        actions=cat("actions"),
        next_observations=cat("next_observations"),
        dones=cat("dones"),
        rewards=cat("rewards"),
        discounts=cat("discounts") if all(has_disc) else None,
    )
