"""Input and output normalization of :class:`~sb3_uduc.dynamics.ensemble.ProbabilisticEnsemble`.

Inputs ``[obs, action]`` are normalized with a per-dimension mean and standard deviation (floored at
``min_std``); outputs may be standardized too (identity until :meth:`NormalizerMixin.fit_output_normalizer`
is called). The statistics are buffers of the ensemble itself (``input_mean``, ``input_std``, ``output_mean``,
``output_std``), so they travel with its state dict.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

#: What the ensemble and its trainer accept as data.
ArrayOrTensor = np.ndarray | Tensor


def as_float_tensor(value: ArrayOrTensor, device: torch.device, name: str) -> Tensor:
    """``value`` as a float32 tensor on ``device``.

    :param value: a numpy array or a torch tensor.
    :param device: target device.
    :param name: the argument's name, for the error message.
    :return: the tensor.
    """
    if isinstance(value, np.ndarray):
        value = torch.as_tensor(value)
    if not isinstance(value, Tensor):
        raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(value).__name__}")
    return value.to(device=device, dtype=torch.float32)


class NormalizerMixin(nn.Module):
    """Normalizer buffers and methods of a dynamics model over ``[obs, action] -> [delta obs (or obs), reward]``.

    The model sets ``obs_dim``, ``act_dim``, ``in_dim``, ``out_dim``, ``min_std`` and ``target``, defines
    :attr:`device` and calls :meth:`_register_normalizer` in its constructor.
    """

    obs_dim: int
    act_dim: int
    in_dim: int
    out_dim: int
    min_std: float
    target: str
    input_mean: Tensor
    input_std: Tensor
    output_mean: Tensor
    output_std: Tensor

    @property
    def device(self) -> torch.device:
        """Device of the model (defined by the model class)."""
        raise NotImplementedError

    def _register_normalizer(self) -> None:
        """Register the identity normalizer as buffers (``input_mean``, ``input_std``, ``output_*``)."""
        self.register_buffer("input_mean", torch.zeros(self.in_dim))
        self.register_buffer("input_std", torch.ones(self.in_dim))
        self.register_buffer("output_mean", torch.zeros(self.out_dim))
        self.register_buffer("output_std", torch.ones(self.out_dim))

    @torch.no_grad()
    def fit_normalizer(self, obs: ArrayOrTensor, actions: ArrayOrTensor) -> None:
        """Set the input normalizer from data: per-dimension mean and std of ``[obs, action]``.

        The std is floored at ``min_std`` (a constant input dimension would otherwise divide by zero).

        :param obs: observations ``[N, obs_dim]``.
        :param actions: actions ``[N, act_dim]``.
        """
        inputs = self._raw_inputs(obs, actions)
        if inputs.shape[0] < 2:
            raise ValueError(f"fit_normalizer needs at least 2 rows, got {inputs.shape[0]}")
        self.input_mean.copy_(inputs.mean(dim=0))
        self.input_std.copy_(inputs.std(dim=0).clamp_min(self.min_std))

    def _raw_inputs(self, obs: ArrayOrTensor, actions: ArrayOrTensor) -> Tensor:
        obs_t = as_float_tensor(obs, self.device, "obs")
        act_t = as_float_tensor(actions, self.device, "actions")
        if obs_t.dim() != 2 or obs_t.shape[1] != self.obs_dim:
            raise ValueError(f"obs must be [N, obs_dim={self.obs_dim}], got shape {tuple(obs_t.shape)}")
        if act_t.dim() != 2 or act_t.shape[1] != self.act_dim or act_t.shape[0] != obs_t.shape[0]:
            raise ValueError(
                f"actions must be [N={obs_t.shape[0]}, act_dim={self.act_dim}], got shape {tuple(act_t.shape)}"
            )
        return torch.cat([obs_t, act_t], dim=-1)

    def normalize_inputs(self, obs: ArrayOrTensor, actions: ArrayOrTensor) -> Tensor:
        """Concatenate and normalize ``[obs, action]``.

        :param obs: observations ``[N, obs_dim]``.
        :param actions: actions ``[N, act_dim]``.
        :return: normalized inputs ``[N, obs_dim + act_dim]``.
        """
        return (self._raw_inputs(obs, actions) - self.input_mean) / self.input_std

    def targets(self, obs: Tensor, next_obs: Tensor, rewards: Tensor) -> Tensor:
        """Regression targets in original units: ``[next_obs - obs, reward]`` or ``[next_obs, reward]``.

        :param obs: observations ``[N, obs_dim]``.
        :param next_obs: next observations ``[N, obs_dim]``.
        :param rewards: rewards ``[N]``.
        :return: ``[N, obs_dim + 1]``.
        """
        first = next_obs - obs if self.target == "delta" else next_obs
        return torch.cat([first, rewards.reshape(-1, 1)], dim=-1)

    @torch.no_grad()
    def fit_output_normalizer(self, targets: Tensor | None) -> None:
        """Standardize the outputs with the per-dimension mean and std of ``targets`` (``None``: identity).

        :param targets: targets in original units ``[N, obs_dim + 1]`` (see :meth:`targets`), or ``None``.
        """
        if targets is None:
            self.output_mean.zero_()
            self.output_std.fill_(1.0)
            return
        if targets.dim() != 2 or targets.shape[1] != self.out_dim or targets.shape[0] < 2:
            raise ValueError(f"targets must be [N >= 2, {self.out_dim}], got shape {tuple(targets.shape)}")
        self.output_mean.copy_(targets.mean(dim=0))
        self.output_std.copy_(targets.std(dim=0).clamp_min(self.min_std))

    def normalize_targets(self, targets: Tensor) -> Tensor:
        """Original-unit targets -> the standardized units the model's ``forward`` predicts.

        :param targets: ``[..., obs_dim + 1]``.
        :return: same shape.
        """
        return (targets - self.output_mean) / self.output_std

    def denormalize(self, mean: Tensor, logvar: Tensor) -> tuple[Tensor, Tensor]:
        """Standardized ``(mean, logvar)`` from the model's ``forward`` -> original units.

        :param mean: ``[..., obs_dim + 1]``.
        :param logvar: same shape.
        :return: ``(mean, logvar)`` in original units.
        """
        return mean * self.output_std + self.output_mean, logvar + 2.0 * torch.log(self.output_std)

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: object, **kwargs: object) -> None:  # type: ignore[override]
        # State dicts saved before output standardization existed carry no output normalizer: identity.
        for name, default in (("output_mean", 0.0), ("output_std", 1.0)):
            state_dict.setdefault(prefix + name, torch.full((self.out_dim,), default, device=self.device))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)  # type: ignore[arg-type]
