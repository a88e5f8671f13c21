"""Holdout scoring and early stopping of :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`.

:func:`holdout_scores` gives every member's MSE / NLL on held-out rows, :func:`holdout_r2` the ensemble mean's
per-dimension R^2 in original units, and :class:`EarlyStopping` keeps each member's best weights and counts the
epochs since the last significant improvement.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.losses import gaussian_nll


@torch.no_grad()
def holdout_scores(
    ensemble: ProbabilisticEnsemble, x: Tensor, y: Tensor, nll_reduction: str, chunk: int = 10_000
) -> dict[str, Tensor]:
    """Per-member holdout scores on normalized inputs ``x [N, in]`` and targets ``y [N, D]``.

    :param ensemble: the ensemble.
    :param x: normalized inputs.
    :param y: targets ``[delta obs, reward]`` (in the units the ensemble's ``forward`` predicts).
    :param nll_reduction: reduction of the NLL over output dims (``"mean"`` or ``"sum"``).
    :param chunk: rows per forward pass.
    :return: dict of ``[B]`` tensors ``mse``, ``nll``, ``logvar`` and a scalar ``disagreement`` (variance
        of the members' means across members, averaged over rows and output dims).
    """
    n_members = ensemble.ensemble_size
    sums = {k: torch.zeros(n_members, device=x.device) for k in ("mse", "nll", "logvar")}
    disagreement = torch.zeros((), device=x.device)
    for start in range(0, x.shape[0], chunk):
        xc, yc = x[start : start + chunk], y[start : start + chunk]
        mean, logvar = ensemble(xc)
        sums["mse"] += (mean - yc).square().mean(dim=-1).sum(dim=1)
        sums["nll"] += gaussian_nll(mean, logvar, yc, nll_reduction).sum(dim=1)
        sums["logvar"] += logvar.mean(dim=-1).sum(dim=1)
        if n_members > 1:
            disagreement += mean.var(dim=0).mean(dim=-1).sum()
    out = {k: v / x.shape[0] for k, v in sums.items()}
    out["disagreement"] = disagreement / x.shape[0]
    return out


@torch.no_grad()
def holdout_r2(
    ensemble: ProbabilisticEnsemble, x: Tensor, obs: Tensor, y_raw: Tensor, chunk: int = 10_000
) -> Tensor:
    """Per-dimension R^2 of the ensemble-mean prediction of ``[delta obs, reward]``, in original units.

    ``1 - SSE_d / SST_d`` over the rows; with ``target="next_obs"`` the prediction is turned into a delta
    first, so the figure means the same for both targets. Dimensions with (near) zero variance are NaN.

    :param ensemble: the ensemble.
    :param x: normalized inputs ``[N, in]``.
    :param obs: the rows' observations ``[N, obs_dim]`` (original units).
    :param y_raw: targets in original units (:meth:`ProbabilisticEnsemble.targets`).
    :param chunk: rows per forward pass.
    :return: ``[obs_dim + 1]``.
    """
    ens = ensemble
    preds = []
    for start in range(0, x.shape[0], chunk):
        mean, _ = ens(x[start : start + chunk])
        preds.append(torch.addcmul(ens.output_mean, mean.mean(dim=0), ens.output_std))
    pred = torch.cat(preds)
    truth = y_raw.clone()
    if ens.target == "next_obs":
        pred[:, : ens.obs_dim] -= obs
        truth[:, : ens.obs_dim] -= obs
    sse = (truth - pred).square().sum(dim=0)
    sst = (truth - truth.mean(dim=0)).square().sum(dim=0)
    r2 = 1.0 - sse / sst.clamp_min(1e-12)
    return torch.where(sst > 1e-10 * truth.shape[0], r2, torch.full_like(r2, float("nan")))


class EarlyStopping:
    """Per-member best weights and the patience counter of one training round.

    Any gain in a member's holdout score is kept (checkpoint); only a gain above the relative
    ``improvement_threshold`` over the score at the last *significant* improvement (not the running best, as
    MBPO's ``_save_best`` and mbrl-lib do) resets the patience counter.

    :param params: the ensemble's parameters (member dimension first), updated in place by training; their
        current values start as the best.
    :param best_score: ``[B]`` starting best scores (``inf``: any first epoch improves).
    :param improvement_threshold: relative gain that counts as significant.
    :param patience: epochs without a significant gain before stopping.
    """

    def __init__(
        self, params: list[nn.Parameter], best_score: Tensor, improvement_threshold: float, patience: int
    ) -> None:
        self.params = params
        self.best_params = [p.detach().clone() for p in params]
        self.best_score = best_score
        # Reference for "significant": the score at the last significant improvement (not the running best).
        self.ref_score = best_score.clone()
        self.improvement_threshold = improvement_threshold
        self.patience = patience
        self.epochs_since_update = 0

    def update(self, score: Tensor) -> bool:
        """Record one epoch's holdout scores (and the weights of the members that improved).

        :param score: ``[B]`` holdout scores after the epoch.
        :return: whether the round should stop (``patience`` epochs without a significant gain).
        """
        # Any gain is kept (checkpoint); only a gain above the relative threshold resets the
        # patience counter. Requiring the threshold for the checkpoint too would restore the
        # round's starting weights whenever a round gains < 1%, and a model refitted every 250
        # env steps with few gradient steps per round would then never accumulate learning.
        better = score < self.best_score
        gain = (self.ref_score - score) / self.ref_score.abs().clamp_min(1e-12)
        significant = torch.isinf(self.ref_score) | (gain > self.improvement_threshold)
        if bool(better.any()):
            mask = better.view(-1, 1, 1)
            self.best_params = [
                torch.where(mask, p.detach(), bp) for p, bp in zip(self.params, self.best_params, strict=True)
            ]
            self.best_score = torch.where(better, score, self.best_score)
        if bool(significant.any()):
            self.ref_score = torch.where(significant, score, self.ref_score)
            self.epochs_since_update = 0
        else:
            self.epochs_since_update += 1
        return self.epochs_since_update >= self.patience

    @torch.no_grad()
    def restore(self) -> None:
        """Copy each member's best weights back into the parameters."""
        for p, bp in zip(self.params, self.best_params, strict=True):
            p.copy_(bp)
