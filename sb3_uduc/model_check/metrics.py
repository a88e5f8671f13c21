"""How an ensemble fits a set of transitions: the figures of the model-level check, per set.

Every figure is in the ensemble's standardized output units (targets divided by the nominal training data's
per-dimension std, as the trainer fits them), averaged over the ``obs_dim + 1`` output dimensions, so figures
of different ensembles fitted on the same nominal data compare directly. Per set:

- ``r2``: mean over output dims of the ensemble-mean R^2 (:func:`~sb3_uduc.dynamics.holdout.holdout_r2`);
- ``ens_mse``: squared error of the ensemble mean; ``best_member_mse``: of the member that fits the whole set
  best (the member a robust controller would want); ``member_mse``: the members' average;
- ``member_nll``: the members' average Gaussian NLL; ``mixture_nll``: the NLL of the equal-weight mixture of
  the members (with the ``log 2 pi`` constant), per output dim;
- ``disagreement``: the std over members of their means, averaged over rows and dims;
- ``spearman``: rank correlation over the rows between the row's disagreement and the row's ensemble-mean error
  (does the ensemble know where it is wrong?).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.holdout import holdout_r2
from sb3_uduc.model_check.data import Transitions

__all__ = ["METRICS", "ensemble_metrics", "spearman"]

#: The figures :func:`ensemble_metrics` returns, in table order.
METRICS: tuple[str, ...] = (
    "r2",
    "ens_mse",
    "best_member_mse",
    "member_mse",
    "member_nll",
    "mixture_nll",
    "disagreement",
    "spearman",
)


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation of two equal-length vectors (average ranks for ties).

    :param a: first values
    :param b: second values
    :return: the correlation; NaN where either vector is constant
    """
    from scipy.stats import rankdata

    ra, rb = rankdata(a), rankdata(b)
    if np.ptp(ra) == 0 or np.ptp(rb) == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


@torch.no_grad()
def ensemble_metrics(
    ensemble: ProbabilisticEnsemble,
    data: Transitions,
    chunk: int = 10_000,
    scale: tuple[Tensor, Tensor] | None = None,
) -> dict[str, float]:
    """The check's figures (:data:`METRICS`) of ``ensemble`` on ``data``.

    :param ensemble: a fitted ensemble (its normalizers are those of its last training round)
    :param data: the transitions to score
    :param chunk: rows per forward pass
    :param scale: per-output-dim ``(mean, std)`` in original units to express the figures in (ensembles
        trained on different data compare in one unit); ``None``: the ensemble's own output normalizer
    :return: ``{metric: value}``
    """
    ens = ensemble
    device = ens.device
    obs, act, nxt, rew = (torch.as_tensor(a, device=device) for a in data.arrays())
    x = ens.normalize_inputs(obs, act)
    y_raw = ens.targets(obs, nxt, rew)
    if scale is None:
        y = ens.normalize_targets(y_raw)
    else:
        scale_mean, scale_std = (torch.as_tensor(t, device=device, dtype=y_raw.dtype) for t in scale)
        y = (y_raw - scale_mean) / scale_std
    n_members, n_rows = ens.ensemble_size, x.shape[0]
    sq_member = torch.zeros(n_members, dtype=torch.float64, device=device)
    nll_member = torch.zeros(n_members, dtype=torch.float64, device=device)
    row_err: list[Tensor] = []
    row_dis: list[Tensor] = []
    mixture = torch.zeros((), dtype=torch.float64, device=device)
    log_b = math.log(n_members)
    for start in range(0, n_rows, chunk):
        mean, logvar = ens(x[start : start + chunk])  # [B, n, D]
        if scale is not None:  # standardized by the ensemble -> original units -> standardized by ``scale``
            mean, logvar = ens.denormalize(mean, logvar)
            mean, logvar = (mean - scale_mean) / scale_std, logvar - 2.0 * torch.log(scale_std)
        yc = y[start : start + chunk]
        diff = mean - yc
        sq_member += diff.square().mean(dim=-1).sum(dim=1).double()
        # Gaussian log density per member and row, summed over dims (with the constant).
        log_pdf = -0.5 * (diff.square() * torch.exp(-logvar) + logvar + math.log(2 * math.pi)).sum(dim=-1)
        nll_member += (-log_pdf).sum(dim=1).double()
        mixture += (-(torch.logsumexp(log_pdf, dim=0) - log_b)).sum().double()
        row_err.append((mean.mean(dim=0) - yc).square().mean(dim=-1))
        row_dis.append(mean.std(dim=0).mean(dim=-1) if n_members > 1 else torch.zeros_like(row_err[-1]))
    n_dims = ens.out_dim
    err = torch.cat(row_err)
    dis = torch.cat(row_dis)
    member_mse = sq_member / n_rows
    return {
        "r2": float(np.nanmean(holdout_r2(ens, x, obs, y_raw, chunk).cpu().numpy())),
        "ens_mse": float(err.mean()),
        "best_member_mse": float(member_mse.min()),
        "member_mse": float(member_mse.mean()),
        "member_nll": float(nll_member.mean() / (n_rows * n_dims)),
        "mixture_nll": float(mixture / (n_rows * n_dims)),
        "disagreement": float(dis.mean()),
        "spearman": spearman(dis.cpu().numpy(), err.cpu().numpy()),
    }
