"""Trainer of the cart-pole physics-parameter ensemble (paper Sec. 4.3, Algorithm 2's model update).

:class:`PhysicsEnsembleTrainer` fits a :class:`~sb3_uduc.dynamics.physics_ensemble.CartpolePhysicsEnsemble`
with the shared losses of :mod:`sb3_uduc.dynamics.losses`: ``"nll"`` (:func:`gaussian_nll`, the paper's
"ensemble") or ``"uduc"`` (:func:`uduc_loss`: temperature ``tau``, self-regularization, negatives sampled from
Polyak-averaged target copies of the parameters).
"""

from __future__ import annotations

import numpy as np
import torch

from sb3_uduc.dynamics.losses import gaussian_nll, uduc_loss
from sb3_uduc.dynamics.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.envs.cartpole import cartpole_step

__all__ = ["PHYSICS_LOSSES", "PhysicsEnsembleTrainer"]

#: Losses accepted by :class:`PhysicsEnsembleTrainer`.
PHYSICS_LOSSES: tuple[str, ...] = ("nll", "uduc")


class PhysicsEnsembleTrainer:
    """Fits a :class:`CartpolePhysicsEnsemble` with the NLL (paper: "ensemble") or the UDUC loss.

    One :meth:`fit` call is one model update of Algorithm 2: ``epochs`` passes of minibatches of
    ``batch_size`` over the data collected so far (the mbrl-lib PETS example whose CEM/model settings Table 6
    repeats trains 50 epochs per update). With ``bootstrap`` every member gets its own bootstrap resample
    ``D_b`` of the data (drawn anew at each update, paper Sec. 2.1), so member ``b``'s minibatch rows differ from
    member ``j``'s; UDUC's negatives for member ``b`` are then samples of every target member ``j`` at member
    ``b``'s rows. Each gradient step sums the members' mean losses, takes an Adam step on the log-parameters
    and Polyak-updates the target copies with ``target_rho``.

    :param ensemble: the ensemble to train
    :param loss: ``"nll"`` or ``"uduc"``
    :param uduc_tau: temperature tau of the UDUC loss (> 0)
    :param reg_coef: coefficient of UDUC's log-sum-exp term (1 = Eq. 3 exactly)
    :param self_regularization: include each member's own target sample in its contrast set
    :param nll_reduction: NLL reduction over the 4 state dims (``"mean"`` or ``"sum"``); sets UDUC's scale
    :param target_rho: Polyak rate of the target copies, per gradient step
    :param lr: Adam learning rate (Table 6: 1e-3)
    :param batch_size: minibatch size (Table 6: 32)
    :param epochs: passes over the (bootstrapped) data per :meth:`fit` call
    :param bootstrap: one bootstrap resample of the data per member (else all members share the rows)
    :param seed: seed of the trainer's generator (resamples, minibatches and negative samples)
    """

    def __init__(
        self,
        ensemble: CartpolePhysicsEnsemble,
        loss: str = "uduc",
        uduc_tau: float = 1.0,
        reg_coef: float = 1.0,
        self_regularization: bool = True,
        nll_reduction: str = "mean",
        target_rho: float = 0.01,
        lr: float = 1e-3,
        batch_size: int = 32,
        epochs: int = 50,
        bootstrap: bool = True,
        seed: int | None = None,
    ) -> None:
        if loss not in PHYSICS_LOSSES:
            raise ValueError(f"unknown loss {loss!r}; valid choices: {', '.join(PHYSICS_LOSSES)}")
        if not uduc_tau > 0:
            raise ValueError(f"uduc_tau must be > 0, got {uduc_tau!r}")
        if nll_reduction not in ("mean", "sum"):
            raise ValueError(f"unknown nll_reduction {nll_reduction!r}; valid choices: mean, sum")
        if batch_size < 1 or epochs < 0:
            raise ValueError(f"need batch_size >= 1 and epochs >= 0, got {batch_size}, {epochs}")
        if not 0.0 <= target_rho <= 1.0:
            raise ValueError(f"target_rho must be in [0, 1], got {target_rho!r}")
        if not ensemble.log_mass.requires_grad:
            raise ValueError(
                "this ensemble is fixed (learnable=False); the single/uniform baselines are not trained"
            )
        self.ensemble = ensemble
        self.loss = loss
        self.uduc_tau = float(uduc_tau)
        self.reg_coef = float(reg_coef)
        self.self_regularization = bool(self_regularization)
        self.nll_reduction = nll_reduction
        self.target_rho = float(target_rho)
        self.batch_size = int(batch_size)
        self.epochs = int(epochs)
        self.bootstrap = bool(bootstrap)
        self.optimizer = torch.optim.Adam([ensemble.log_mass, ensemble.log_length], lr=lr)
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()  # non-deterministic, without touching torch's global RNG
        else:
            self.generator.manual_seed(int(seed))
        self.n_updates = 0

    def loss_terms(
        self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-member, per-row losses on one minibatch (each member its own rows).

        :param obs: ``[B, N, 4]`` (or ``[N, 4]``, shared by all members)
        :param actions: ``[B, N, 1]`` (or ``[N, 1]``)
        :param next_obs: ``[B, N, 4]`` (or ``[N, 4]``) observed next states
        :return: ``(loss [B, N], regularizer [B, N])`` (the regularizer is zeros for ``"nll"``)
        """
        ens = self.ensemble
        if obs.dim() == 2:
            obs, actions, next_obs = (t.expand(ens.ensemble_size, *t.shape) for t in (obs, actions, next_obs))
        mass, length = ens.params()
        mean = cartpole_step(
            obs, actions, mass[:, None], length[:, None]
        )  # member b at its own rows: [B, N, 4]
        if self.loss == "nll":
            nll = gaussian_nll(mean, ens.logvar, next_obs, self.nll_reduction)
            return nll, torch.zeros_like(nll)
        with torch.no_grad():
            mt, lt = ens.params(use_target=True)
            # target member j at member b's rows: [J, B, N, 4]
            target_mean = cartpole_step(
                obs.unsqueeze(0), actions.unsqueeze(0), mt[:, None, None], lt[:, None, None]
            )
            negatives = target_mean + ens.noise_std * torch.randn(target_mean.shape, generator=self.generator)
        return uduc_loss(
            mean,
            ens.logvar,
            next_obs,
            negatives,
            tau=self.uduc_tau,
            reg_coef=self.reg_coef,
            self_regularization=self.self_regularization,
            reduction=self.nll_reduction,
        )

    def fit(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray) -> dict[str, float]:
        """One model update: ``epochs`` passes of minibatches over the (per-member bootstrapped) data.

        :param obs: ``[N, 4]`` states
        :param actions: ``[N, 1]`` actions
        :param next_obs: ``[N, 4]`` next states
        :return: ``train_loss`` and ``regularizer`` (per member and row, mean over the last epoch),
            ``data_nll`` (NLL of all the data after the update, mean over members), ``grad_steps``
        """
        o = torch.as_tensor(np.asarray(obs), dtype=torch.float32).reshape(-1, 4)
        a = torch.as_tensor(np.asarray(actions), dtype=torch.float32).reshape(-1, 1)
        o2 = torch.as_tensor(np.asarray(next_obs), dtype=torch.float32).reshape(-1, 4)
        n = o.shape[0]
        if not (n == a.shape[0] == o2.shape[0]) or n == 0:
            raise ValueError(f"need the same number (>= 1) of rows, got {n}, {a.shape[0]}, {o2.shape[0]}")
        n_members = self.ensemble.ensemble_size
        if self.bootstrap:
            rows = torch.randint(n, (n_members, n), generator=self.generator)
        else:
            rows = torch.arange(n).expand(n_members, n)
        steps = 0
        loss_sum = reg_sum = 0.0
        n_batches = 0
        for _ in range(self.epochs):
            order = rows[:, torch.randperm(n, generator=self.generator)]
            loss_sum = reg_sum = 0.0
            n_batches = 0
            for start in range(0, n, self.batch_size):
                idx = order[:, start : start + self.batch_size]  # [B, n_batch]
                per_row, reg_rows = self.loss_terms(o[idx], a[idx], o2[idx])
                loss = per_row.mean(dim=1).sum()
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                self.ensemble.update_target(self.target_rho)
                steps += 1
                n_batches += 1
                loss_sum += float(loss.detach()) / n_members
                reg_sum += float(reg_rows.detach().mean())
        self.n_updates += 1
        with torch.no_grad():
            nll = gaussian_nll(self.ensemble.member_means(o, a), self.ensemble.logvar, o2, self.nll_reduction)
        return {
            "train_loss": loss_sum / max(n_batches, 1),
            "regularizer": reg_sum / max(n_batches, 1),
            "data_nll": float(nll.mean()),
            "grad_steps": float(steps),
        }
