"""Data handling of :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`: checks, holdout split, bootstrap, batches.

One training round (:func:`prepare_round`) refits the ensemble's normalizers on the round's transitions, splits
off a holdout set and draws a bootstrap of the remaining rows per member; :func:`epoch_batches` then yields one
epoch of mini-batches in a fresh random order.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from torch import Tensor

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.normalization import ArrayOrTensor


def _finite_tensor(value: ArrayOrTensor, name: str, device: torch.device) -> Tensor:
    if isinstance(value, np.ndarray):
        value = torch.as_tensor(value)
    if not isinstance(value, Tensor):
        raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(value).__name__}")
    tensor = value.detach().to(device=device, dtype=torch.float32)
    if not bool(torch.isfinite(tensor).all()):
        bad = int((~torch.isfinite(tensor)).sum())
        raise ValueError(f"{name} contains {bad} non-finite value(s) (NaN or inf); clean the data first")
    return tensor


def checked_transitions(
    ensemble: ProbabilisticEnsemble,
    obs: ArrayOrTensor,
    actions: ArrayOrTensor,
    next_obs: ArrayOrTensor,
    rewards: ArrayOrTensor,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Transitions as finite float32 tensors on the ensemble's device, with one clear error for bad shapes.

    :param ensemble: the ensemble (its ``obs_dim``, ``act_dim`` and device).
    :param obs: observations ``[N, obs_dim]``.
    :param actions: actions ``[N, act_dim]``.
    :param next_obs: next observations ``[N, obs_dim]``.
    :param rewards: rewards ``[N]`` or ``[N, 1]``.
    :return: ``(obs, actions, next_obs, rewards [N])``.
    """
    ens = ensemble
    shapes = {k: tuple(np.shape(v)) for k, v in (("obs", obs), ("actions", actions), ("next_obs", next_obs))}
    shapes["rewards"] = tuple(np.shape(rewards))
    n = shapes["obs"][0] if shapes["obs"] else -1
    expected = {
        "obs": (n, ens.obs_dim),
        "actions": (n, ens.act_dim),
        "next_obs": (n, ens.obs_dim),
    }
    ok = all(shapes[k] == v for k, v in expected.items()) and shapes["rewards"] in ((n,), (n, 1))
    if not ok or n < 2:
        raise ValueError(
            f"expected obs [N, {ens.obs_dim}], actions [N, {ens.act_dim}], next_obs [N, {ens.obs_dim}], "
            f"rewards [N] or [N, 1] with the same N >= 2; got "
            + ", ".join(f"{k} {list(v)}" for k, v in shapes.items())
        )
    device = ens.device
    return (
        _finite_tensor(obs, "obs", device),
        _finite_tensor(actions, "actions", device),
        _finite_tensor(next_obs, "next_obs", device),
        _finite_tensor(rewards, "rewards", device).reshape(n),
    )


def buffer_transitions(buffer: ReplayBuffer) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The stored transitions of an SB3 :class:`~stable_baselines3.common.buffers.ReplayBuffer`, one row each.

    Uses the stored ``next_observations`` (SB3 already stores the true final observation of truncated
    episodes there). Buffers with ``optimize_memory_usage=True`` are rejected, since their next observation at
    an episode boundary is the next episode's first one.

    :param buffer: replay buffer with flat observation and action spaces.
    :return: ``(obs, actions, next_obs, rewards)``, ``[size * n_envs, ...]`` (rewards flat).
    """
    if not isinstance(buffer, ReplayBuffer):
        raise TypeError(
            f"fit_buffer needs a stable_baselines3 ReplayBuffer (flat Box spaces), got {type(buffer).__name__}"
        )
    if buffer.optimize_memory_usage:
        raise ValueError(
            "fit_buffer does not support ReplayBuffer(optimize_memory_usage=True): next observations at "
            "episode boundaries are not stored"
        )
    size = buffer.buffer_size if buffer.full else buffer.pos
    if size == 0:
        raise ValueError("the replay buffer is empty")

    def rows(array: np.ndarray) -> np.ndarray:
        return array[:size].reshape(size * buffer.n_envs, -1)

    return (
        rows(buffer.observations),
        rows(buffer.actions),
        rows(buffer.next_observations),
        rows(buffer.rewards).reshape(-1),
    )


@dataclass
class RoundData:
    """One training round's rows, split and bootstrapped (inputs normalized, targets in the fitted units).

    :param obs: the round's observations in original units ``[N, obs_dim]``.
    :param y_raw: targets in original units ``[N, obs_dim + 1]``.
    :param hold_idx: holdout rows ``[n_holdout]``.
    :param train_idx: training rows ``[n_train]``.
    :param x_train: normalized training inputs.
    :param y_train: training targets.
    :param x_hold: normalized holdout inputs.
    :param y_hold: holdout targets.
    :param boot_draws: ``[B, n_train]`` bootstrap draws (training-row indices drawn with replacement).
    :param weights: ``[B, n_train]`` row weights (bootstrap multiplicities with ``"weights"``, else ones).
    """

    obs: Tensor
    y_raw: Tensor
    hold_idx: Tensor
    train_idx: Tensor
    x_train: Tensor
    y_train: Tensor
    x_hold: Tensor
    y_hold: Tensor
    boot_draws: Tensor
    weights: Tensor

    @property
    def n_train(self) -> int:
        """Number of training rows."""
        return int(self.x_train.shape[0])

    @property
    def n_holdout(self) -> int:
        """Number of holdout rows."""
        return int(self.x_hold.shape[0])


def prepare_round(
    ensemble: ProbabilisticEnsemble,
    transitions: tuple[Tensor, Tensor, Tensor, Tensor],
    *,
    target_normalization: bool,
    holdout_ratio: float,
    max_holdout: int,
    bootstrap: str,
    generator: torch.Generator,
    limited: bool,
) -> RoundData:
    """Refit the normalizers on the round's transitions, split off the holdout set and draw the bootstrap.

    :param ensemble: the ensemble (its normalizers are refitted here).
    :param transitions: ``(obs, actions, next_obs, rewards)`` from :func:`checked_transitions`.
    :param target_normalization: standardize the targets (else the output normalizer is the identity).
    :param holdout_ratio: fraction of rows held out (at least one row when > 0 and ``max_holdout`` > 0).
    :param max_holdout: cap on the number of holdout rows.
    :param bootstrap: ``"weights"``, ``"resample"`` or ``"none"``.
    :param generator: random generator of the split and the bootstrap.
    :param limited: whether the round has an epoch or step cap (required without a holdout set).
    :return: the round's data.
    """
    obs_t, act_t, next_t, rew_t = transitions
    ens = ensemble
    device = ens.device
    n_members = ens.ensemble_size
    ens.fit_normalizer(obs_t, act_t)
    x_all = ens.normalize_inputs(obs_t, act_t)
    y_raw = ens.targets(obs_t, next_t, rew_t)
    ens.fit_output_normalizer(y_raw if target_normalization else None)
    y_all = ens.normalize_targets(y_raw)
    n = x_all.shape[0]
    n_holdout = min(max_holdout, int(n * holdout_ratio))
    if holdout_ratio > 0 and max_holdout > 0:
        n_holdout = max(n_holdout, 1)
    if n_holdout == 0 and not limited:
        raise ValueError("without a holdout set (holdout_ratio=0) set max_epochs or max_steps")
    perm = torch.randperm(n, device=device, generator=generator)
    hold_idx, train_idx = perm[:n_holdout], perm[n_holdout:]
    n_train = int(train_idx.shape[0])

    boot_draws = torch.randint(n_train, (n_members, n_train), device=device, generator=generator)
    if bootstrap == "weights":
        weights = torch.zeros(n_members, n_train, device=device)
        weights.scatter_add_(1, boot_draws, torch.ones_like(weights))
    else:
        weights = torch.ones(n_members, n_train, device=device)
    return RoundData(
        obs=obs_t,
        y_raw=y_raw,
        hold_idx=hold_idx,
        train_idx=train_idx,
        x_train=x_all[train_idx],
        y_train=y_all[train_idx],
        x_hold=x_all[hold_idx],
        y_hold=y_all[hold_idx],
        boot_draws=boot_draws,
        weights=weights,
    )


def epoch_batches(
    data: RoundData, bootstrap: str, batch_size: int, generator: torch.Generator
) -> Iterator[tuple[Tensor, Tensor, Tensor]]:
    """One epoch of mini-batches in a fresh random order (drawn when the first batch is requested).

    With ``"resample"`` every member gets its own rows from its bootstrap draws (``x`` is ``[B, n, in]``);
    otherwise all members share the rows (``x`` is ``[n, in]``) and ``w`` holds their per-member weights.

    :param data: the round's data.
    :param bootstrap: ``"weights"``, ``"resample"`` or ``"none"``.
    :param batch_size: rows per member per batch.
    :param generator: random generator of the order.
    :return: an iterator of ``(x, y, w)`` with ``w`` ``[B, n]``.
    """
    n_train = data.n_train
    n_members = data.weights.shape[0]
    device = data.x_train.device
    if bootstrap == "resample":
        order = torch.argsort(torch.rand(n_members, n_train, device=device, generator=generator), dim=1)
    else:
        order = torch.randperm(n_train, device=device, generator=generator)
    for b in range(math.ceil(n_train / batch_size)):
        sl = slice(b * batch_size, (b + 1) * batch_size)
        if bootstrap == "resample":
            rows = data.boot_draws.gather(1, order[:, sl])  # [B, n]
            yield data.x_train[rows], data.y_train[rows], data.weights[:, : rows.shape[1]]
        else:
            rows = order[sl]
            yield data.x_train[rows], data.y_train[rows], data.weights[:, rows]
