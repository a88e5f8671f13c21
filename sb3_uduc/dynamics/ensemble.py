"""Vectorized probabilistic ensemble (PETS/MBPO style) with per-member target networks.

All ``B`` members are evaluated at once: every layer holds weights shaped ``[B, in, out]`` and is applied with
one batched matrix multiply (``torch.baddbmm``) over ``[B, N, in]`` activations, so there is no Python loop
over members (the layers: :mod:`sb3_uduc.dynamics.vectorized`). Each member maps normalized ``[obs, action]``
(the normalizer: :mod:`sb3_uduc.dynamics.normalization`) to the mean and log-variance of a diagonal Gaussian
over ``[next_obs - obs, reward]`` (delta state plus the learned reward).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from stable_baselines3.common.utils import get_device, polyak_update
from torch import Tensor, nn

from sb3_uduc.dynamics.normalization import ArrayOrTensor, NormalizerMixin, as_float_tensor
from sb3_uduc.dynamics.vectorized import grouped_forward, member_layers, mlp_forward

#: What the mean of a member predicts besides the reward (``ProbabilisticEnsemble(target=...)``).
TARGETS: tuple[str, ...] = ("delta", "next_obs")


class ProbabilisticEnsemble(NormalizerMixin, nn.Module):
    """Ensemble of ``B`` Gaussian MLPs over ``[delta obs, reward]``, computed with batched matmuls.

    Architecture (Table 4 of the paper): ``len(hidden_sizes)`` hidden layers with ``activation_fn`` (SiLU),
    a linear output layer producing ``2 * (obs_dim + 1)`` values per member (mean and raw log-variance). The
    log-variance is softly bounded between learnable per-member ``min_logvar`` / ``max_logvar`` (PETS, Chua et
    al. 2018)::

        logvar = max_logvar - softplus(max_logvar - raw)
        logvar = min_logvar + softplus(logvar - min_logvar)

    and :meth:`logvar_bound_penalty` (``coef * sum(max_logvar - min_logvar)``) is added to the training loss
    so that the bounds tighten around the data.

    Inputs are normalized with a per-dimension mean and standard deviation (:meth:`fit_normalizer`, floored at
    ``min_std``) stored as buffers. Outputs may be standardized too (:meth:`fit_output_normalizer`; identity
    until it is called): :meth:`forward` then works in standardized units (what the trainer fits) and
    :meth:`predict` / :meth:`members_distribution` map back to original units. ``target`` chooses what the mean
    predicts: ``"delta"`` (MBPO: ``next_obs - obs``) or ``"next_obs"`` (the next observation itself, as "Fixing
    That Free Lunch", arXiv 2510.01457, recommends together with standardized targets); the last output is the
    reward either way. Every parameter has a target copy ``theta_bar`` (buffers with the prefix
    ``target_``), initialised to ``theta`` and moved with :meth:`update_target`. The state dict therefore holds
    parameters, targets, the normalizer, the log-variance bounds and the elite mask.

    :param obs_dim: observation dimension.
    :param act_dim: action dimension.
    :param ensemble_size: number of members ``B``.
    :param hidden_sizes: hidden layer widths (default: 4 x 200, Table 4).
    :param activation_fn: activation module class (default ``nn.SiLU``).
    :param init_max_logvar: initial upper log-variance bound.
    :param init_min_logvar: initial lower log-variance bound.
    :param logvar_penalty_coef: coefficient of the bound penalty.
    :param min_std: floor on the input normalizer's standard deviation.
    :param target: ``"delta"`` (default) or ``"next_obs"`` (see above).
    :param device: torch device (``"auto"``: CUDA when available).
    """

    input_mean: Tensor
    input_std: Tensor
    output_mean: Tensor
    output_std: Tensor
    elite_mask: Tensor

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        ensemble_size: int = 5,
        hidden_sizes: Sequence[int] = (200, 200, 200, 200),
        activation_fn: type[nn.Module] = nn.SiLU,
        init_max_logvar: float = 0.5,
        init_min_logvar: float = -10.0,
        logvar_penalty_coef: float = 0.01,
        min_std: float = 1e-3,
        target: str = "delta",
        device: torch.device | str = "auto",
    ) -> None:
        super().__init__()
        if target not in TARGETS:
            raise ValueError(f"Unknown target {target!r}; valid choices: {', '.join(TARGETS)}")
        for name, value in (("obs_dim", obs_dim), ("act_dim", act_dim), ("ensemble_size", ensemble_size)):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if any(int(h) != h or h < 1 for h in hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive integers, got {tuple(hidden_sizes)}")
        if not init_min_logvar < init_max_logvar:
            raise ValueError(
                f"need init_min_logvar < init_max_logvar, got {init_min_logvar}, {init_max_logvar}"
            )
        if min_std <= 0:
            raise ValueError(f"min_std must be > 0, got {min_std}")
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        self.ensemble_size = int(ensemble_size)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.in_dim = self.obs_dim + self.act_dim
        self.out_dim = self.obs_dim + 1  # [delta obs (or next obs), reward]
        self.target = target
        self.logvar_penalty_coef = float(logvar_penalty_coef)
        self.min_std = float(min_std)
        self.activation = activation_fn()
        # Without autograd (target forward, predict) the activation can overwrite its input: ~20 % faster.
        try:
            self.activation_inplace: nn.Module | None = activation_fn(inplace=True)  # type: ignore[call-arg]
        except TypeError:
            self.activation_inplace = None

        n_members = self.ensemble_size
        # MBPO / mbrl-lib initialisation: truncated normal with std 1 / (2 sqrt(fan_in)), zero bias.
        self.weights, self.biases = member_layers(
            [self.in_dim, *self.hidden_sizes, 2 * self.out_dim], n_members
        )
        self.max_logvar = nn.Parameter(torch.full((n_members, 1, self.out_dim), float(init_max_logvar)))
        self.min_logvar = nn.Parameter(torch.full((n_members, 1, self.out_dim), float(init_min_logvar)))

        # Target copy theta_bar of every parameter (same order as ``ordered_parameters()``), as buffers.
        self._target_names: list[str] = []
        n_layers = len(self.weights)
        names = [f"weights_{i}" for i in range(n_layers)] + [f"biases_{i}" for i in range(n_layers)]
        for name, param in zip([*names, "max_logvar", "min_logvar"], self.ordered_parameters(), strict=True):
            self.register_buffer("target_" + name, param.detach().clone())
            self._target_names.append("target_" + name)

        self._register_normalizer()
        self.register_buffer("elite_mask", torch.ones(n_members, dtype=torch.bool))
        self.to(get_device(device))

    # ------------------------------------------------------------------ properties / helpers
    @property
    def device(self) -> torch.device:
        """Device of the parameters."""
        return self.max_logvar.device

    @property
    def num_layers(self) -> int:
        """Number of linear layers (hidden layers + output layer)."""
        return len(self.weights)

    def ordered_parameters(self) -> list[nn.Parameter]:
        """All parameters in a fixed order: layer weights, layer biases, ``max_logvar``, ``min_logvar``.

        :return: list of parameters, each with the member dimension first.
        """
        return [*self.weights, *self.biases, self.max_logvar, self.min_logvar]

    def target_parameters(self) -> list[Tensor]:
        """Target tensors ``theta_bar``, in the same order as :meth:`ordered_parameters`.

        :return: list of buffers.
        """
        return [getattr(self, name) for name in self._target_names]

    def network_parameters(self) -> list[nn.Parameter]:
        """The MLP weights and biases (no log-variance bounds): what the L2 baseline penalizes.

        :return: list of parameters, each with the member dimension first.
        """
        return [*self.weights, *self.biases]

    @property
    def elites(self) -> Tensor:
        """Indices of the elite members (all members unless :meth:`set_elites` chose fewer)."""
        return torch.nonzero(self.elite_mask, as_tuple=False).flatten()

    def set_elites(self, indices: Sequence[int] | Tensor) -> None:
        """Restrict random-member sampling in :meth:`predict` to ``indices``.

        :param indices: member indices (non-empty, each in ``[0, ensemble_size)``).
        """
        idx = torch.as_tensor(indices, dtype=torch.long).flatten()
        if idx.numel() == 0 or int(idx.min()) < 0 or int(idx.max()) >= self.ensemble_size:
            raise ValueError(
                f"elite indices must be a non-empty subset of 0..{self.ensemble_size - 1}, got {idx}"
            )
        mask = torch.zeros(self.ensemble_size, dtype=torch.bool, device=self.device)
        mask[idx.to(self.device)] = True
        self.elite_mask.copy_(mask)

    # ------------------------------------------------------------------ forward
    def _layer_tensors(self, use_target: bool) -> tuple[list[Tensor], list[Tensor], Tensor, Tensor]:
        if not use_target:
            return list(self.weights), list(self.biases), self.max_logvar, self.min_logvar
        targets = self.target_parameters()
        n = self.num_layers
        return targets[:n], targets[n : 2 * n], targets[2 * n], targets[2 * n + 1]

    def _mlp(
        self, x: Tensor, weights: list[Tensor], biases: list[Tensor], max_logvar: Tensor, min_logvar: Tensor
    ) -> tuple[Tensor, Tensor]:
        activation = self.activation
        if self.activation_inplace is not None and not torch.is_grad_enabled():
            activation = self.activation_inplace
        return mlp_forward(x, weights, biases, max_logvar, min_logvar, activation)

    def forward(self, x: Tensor, use_target: bool = False) -> tuple[Tensor, Tensor]:
        """Mean and log-variance of every member for normalized inputs.

        :param x: normalized inputs ``[B, N, in_dim]`` (member ``b`` sees ``x[b]``) or ``[N, in_dim]`` (all
            members see the same rows).
        :param use_target: evaluate the target parameters ``theta_bar`` instead of ``theta``.
        :return: ``(mean, logvar)``, each ``[B, N, obs_dim + 1]`` over ``[delta obs, reward]``.
        """
        if (
            x.dim() not in (2, 3)
            or x.shape[-1] != self.in_dim
            or (x.dim() == 3 and x.shape[0] != self.ensemble_size)
        ):
            raise ValueError(
                f"x must be [B={self.ensemble_size}, N, in_dim={self.in_dim}] or [N, in_dim={self.in_dim}], "
                f"got shape {tuple(x.shape)}"
            )
        return self._mlp(x, *self._layer_tensors(use_target))

    def logvar_bound_penalty(self) -> Tensor:
        """Per-member penalty ``coef * sum(max_logvar - min_logvar)`` that tightens the soft bounds.

        :return: ``[B]``.
        """
        return self.logvar_penalty_coef * (self.max_logvar - self.min_logvar).sum(dim=(1, 2))

    # ------------------------------------------------------------------ prediction (original units)
    @torch.no_grad()
    def members_distribution(
        self, obs: ArrayOrTensor, actions: ArrayOrTensor, use_target: bool = False
    ) -> tuple[Tensor, Tensor]:
        """Every member's Gaussian over ``[delta obs, reward]`` at the given rows (no gradient).

        :param obs: observations ``[N, obs_dim]``.
        :param actions: actions ``[N, act_dim]``.
        :param use_target: use the target parameters.
        :return: ``(mean, logvar)`` in original units, each ``[B, N, obs_dim + 1]``.
        """
        return self.denormalize(*self.forward(self.normalize_inputs(obs, actions), use_target=use_target))

    def _grouped_forward(self, x: Tensor, member_idx: Tensor, use_target: bool) -> tuple[Tensor, Tensor]:
        """Row ``n`` with member ``member_idx[n]`` only (:func:`~sb3_uduc.dynamics.vectorized.grouped_forward`)."""
        return grouped_forward(x, member_idx, *self._layer_tensors(use_target), forward=self._mlp)

    @torch.no_grad()
    def predict(
        self,
        obs: Tensor,
        actions: Tensor,
        member_idx: Tensor | None = None,
        use_target: bool = False,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Next observation and reward in original units, one member per row (trajectory sampling).

        Only the chosen member is computed for each row: rows are grouped by member, padded to the largest
        group and evaluated with one batched matmul per layer.

        :param obs: observations ``[N, obs_dim]``.
        :param actions: actions ``[N, act_dim]``.
        :param member_idx: member index per row ``[N]`` (long); ``None``: a uniformly random elite per row.
        :param use_target: predict with the target parameters ``theta_bar`` (as Algorithm 1's rollouts do).
        :param deterministic: return the mean instead of sampling ``mean + std * eps``.
        :param generator: torch generator for the member choice and the Gaussian noise.
        :return: ``(next_obs [N, obs_dim], reward [N])``.
        """
        x = self.normalize_inputs(obs, actions)
        n_rows = x.shape[0]
        if member_idx is None:
            elites = self.elites
            choice = torch.randint(elites.numel(), (n_rows,), device=self.device, generator=generator)
            member_idx = elites[choice]
        else:
            member_idx = torch.as_tensor(member_idx, device=self.device)
            if member_idx.shape != (n_rows,) or member_idx.dtype not in (torch.int64, torch.int32):
                raise ValueError(
                    f"member_idx must be an integer tensor of shape [N={n_rows}], "
                    f"got {member_idx.dtype} {tuple(member_idx.shape)}"
                )
            member_idx = member_idx.long()
            if n_rows and (int(member_idx.min()) < 0 or int(member_idx.max()) >= self.ensemble_size):
                raise ValueError(
                    f"member_idx values must lie in [0, {self.ensemble_size}), got out-of-range ids"
                )
        if n_rows == 0:
            return x.new_zeros(0, self.obs_dim), x.new_zeros(0)
        mean, logvar = self._grouped_forward(x, member_idx, use_target)
        if deterministic:
            out = mean
        else:
            noise = torch.randn(mean.shape, device=mean.device, dtype=mean.dtype, generator=generator)
            out = mean + torch.exp(0.5 * logvar) * noise
        out = torch.addcmul(self.output_mean, out, self.output_std)  # standardized -> original units
        if self.target == "next_obs":
            return out[:, : self.obs_dim].contiguous(), out[:, self.obs_dim]
        obs_t = as_float_tensor(obs, self.device, "obs")
        return obs_t + out[:, : self.obs_dim], out[:, self.obs_dim]

    # ------------------------------------------------------------------ targets
    @torch.no_grad()
    def update_target(self, rho: float) -> None:
        """Polyak update ``theta_bar <- rho * theta + (1 - rho) * theta_bar`` for every member.

        :param rho: update rate in ``[0, 1]`` (1 copies ``theta``; 0 leaves the targets unchanged).
        """
        if not 0.0 <= rho <= 1.0:
            raise ValueError(f"rho must be in [0, 1], got {rho}")
        polyak_update(self.ordered_parameters(), self.target_parameters(), rho)

    def extra_repr(self) -> str:
        return (
            f"obs_dim={self.obs_dim}, act_dim={self.act_dim}, ensemble_size={self.ensemble_size}, "
            f"hidden_sizes={self.hidden_sizes}, target={self.target}"
        )
