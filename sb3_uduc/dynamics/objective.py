"""The training loss of one mini-batch of :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`, per member.

It combines the shared losses of :mod:`sb3_uduc.dynamics.losses` as the trainer's ``loss`` names them: the
Gaussian NLL alone (``"nll"``), plus the L2 norm of each member's weights (``"l2"``), plus the FDIV regularizer
on widened random inputs (``"fdiv"``), or Eq. 3 with one sample of every member's target network per row
(``"uduc"``); every member's loss also carries the log-variance bound penalty.
"""

from __future__ import annotations

import torch
from torch import Tensor

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.losses import fdiv_regularizer, gaussian_nll, l2_penalty, uduc_loss


def minibatch_loss(
    ensemble: ProbabilisticEnsemble,
    x: Tensor,
    y: Tensor,
    w: Tensor,
    *,
    loss: str,
    reg_coef: float,
    uduc_tau: float,
    self_regularization: bool,
    nll_reduction: str,
    fdiv_noise_scale: float,
    fdiv_squash: str,
    generator: torch.Generator,
) -> tuple[Tensor, dict[str, Tensor]]:
    """Total loss (summed over members) of one mini-batch, and its per-member parts for logging.

    :param ensemble: the ensemble being trained.
    :param x: normalized inputs, ``[N, in]`` (shared by all members) or ``[B, N, in]`` (each member its rows).
    :param y: targets in the ensemble's (standardized) output units, ``[N, D]`` or ``[B, N, D]``.
    :param w: per-member row weights ``[B, N]`` (bootstrap multiplicities).
    :param loss: ``"nll"``, ``"l2"``, ``"fdiv"`` or ``"uduc"``.
    :param reg_coef: regularization coefficient ``lambda``.
    :param uduc_tau: UDUC temperature ``tau``.
    :param self_regularization: include each member's own target sample in its UDUC contrast set.
    :param nll_reduction: reduction of the NLL over output dims (``"mean"`` or ``"sum"``).
    :param fdiv_noise_scale: FDIV inputs are drawn from ``N(0, scale^2)`` in normalized units.
    :param fdiv_squash: map applied to the means before the FDIV distance (see
        :func:`~sb3_uduc.dynamics.losses.fdiv_regularizer`).
    :param generator: random generator of the UDUC target samples and the FDIV inputs.
    :return: ``(total, stats)``: the scalar to minimize and ``[B]`` tensors ``loss``, ``nll``, ``regularizer``.
    """
    ens = ensemble
    mean, logvar = ens(x)
    extra: Tensor | float = 0.0
    if loss == "uduc":
        with torch.no_grad():
            if x.dim() == 2:
                t_mean, t_logvar = ens(x, use_target=True)  # [J=B, N, D]
            else:
                flat = x.reshape(-1, x.shape[-1])  # every target on every member's rows
                t_mean, t_logvar = ens(flat, use_target=True)
                t_mean = t_mean.reshape(ens.ensemble_size, *x.shape[:2], -1)
                t_logvar = t_logvar.reshape_as(t_mean)
            noise = torch.randn(t_mean.shape, device=t_mean.device, generator=generator)
            negatives = torch.addcmul(t_mean, torch.exp(0.5 * t_logvar), noise)
        per_row, reg = uduc_loss(
            mean,
            logvar,
            y,
            negatives,
            tau=uduc_tau,
            reg_coef=reg_coef,
            self_regularization=self_regularization,
            reduction=nll_reduction,
        )
        nll = (per_row - reg_coef * reg).detach()  # the L_PE(s') part
        reg_value = (w * reg.detach()).mean(dim=1)
    else:
        per_row = gaussian_nll(mean, logvar, y, nll_reduction)
        nll = per_row.detach()
        if loss == "l2":
            reg_b = l2_penalty(ens.network_parameters(), per_member=True)
            extra = reg_coef * reg_b
            reg_value = reg_b.detach()
        elif loss == "fdiv":
            shape = (x.shape[-2], ens.in_dim)  # as many points as rows per member
            x_tilde = fdiv_noise_scale * torch.randn(shape, device=x.device, generator=generator)
            reg_b = fdiv_regularizer(ens(x_tilde)[0], reduction=nll_reduction, squash=fdiv_squash)
            extra = reg_coef * reg_b
            reg_value = reg_b.detach()
        else:
            reg_value = torch.zeros(ens.ensemble_size, device=x.device)
    member_loss = (w * per_row).mean(dim=1) + extra + ens.logvar_bound_penalty()
    stats = {"loss": member_loss.detach(), "nll": (w * nll).mean(dim=1), "regularizer": reg_value}
    return member_loss.sum(), stats
