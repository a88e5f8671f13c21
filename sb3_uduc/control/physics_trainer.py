"""Trainer of the cart-pole physics-parameter ensemble (paper Sec. 4.3, Algorithm 2's model update).

:class:`PhysicsEnsembleTrainer` fits a :class:`~sb3_uduc.control.physics_ensemble.CartpolePhysicsEnsemble`
with the loss objects of :mod:`sb3_uduc.dynamics.losses` that the neural ensemble's trainer uses too:
:class:`~sb3_uduc.dynamics.losses.NLL` (the paper's "ensemble") or :class:`~sb3_uduc.dynamics.losses.UDUC`
(temperature ``tau``, self-regularization, negatives sampled from Polyak-averaged target copies of the
parameters), evaluated through :class:`PhysicsLossModel`, and the library's training loop
(:func:`~sb3_uduc.dynamics.epoch_loop.run_epochs`, :func:`~sb3_uduc.dynamics.epoch_loop.gradient_step`): what is
the physics trainer's own is its data (per-member bootstrap resamples, one shared order per epoch), the loss of a
minibatch and its metrics.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np
import torch

from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
from sb3_uduc.dynamics.epoch_loop import gradient_step, run_epochs
from sb3_uduc.dynamics.losses import Loss, gaussian_nll
from sb3_uduc.dynamics.objective import build_loss
from sb3_uduc.envs.cartpole import cartpole_step

__all__ = ["PHYSICS_LOSSES", "PhysicsEnsembleTrainer", "PhysicsLossModel"]

#: Losses accepted by :class:`PhysicsEnsembleTrainer`.
PHYSICS_LOSSES: tuple[str, ...] = ("nll", "uduc")

#: A mini-batch's inputs of the physics ensemble: ``(obs [B, N, 4], actions [B, N, 1])``.
PhysicsInputs = tuple[torch.Tensor, torch.Tensor]


class PhysicsLossModel:
    """The :class:`~sb3_uduc.dynamics.losses.LossModel` of a physics ensemble, on ``(obs, actions)`` pairs.

    Member ``b`` predicts ``cartpole_step(s, a; m_b, l_b)`` with the ensemble's fixed log-variance; it has
    neither network weights (L2) nor an input space to probe (FDIV).

    :param ensemble: the ensemble being trained
    """

    __slots__ = ("ensemble",)

    def __init__(self, ensemble: CartpolePhysicsEnsemble) -> None:
        self.ensemble = ensemble

    def member_predictions(self, inputs: PhysicsInputs) -> tuple[torch.Tensor, torch.Tensor]:
        """Member ``b``'s mean next state at its own rows, and the fixed log-variance.

        :param inputs: ``(obs [B, N, 4], actions [B, N, 1])``
        :return: ``([B, N, 4], [4])``
        """
        obs, actions = inputs
        mass, length = self.ensemble.params()
        return cartpole_step(obs, actions, mass[:, None], length[:, None]), self.ensemble.logvar

    def target_samples(self, inputs: PhysicsInputs, generator: torch.Generator) -> torch.Tensor:
        """One noisy next state of every target member ``j`` at every member ``b``'s rows.

        :param inputs: ``(obs [B, N, 4], actions [B, N, 1])``
        :param generator: random generator of the noise
        :return: ``[J, B, N, 4]``
        """
        obs, actions = inputs
        ens = self.ensemble
        with torch.no_grad():
            mt, lt = ens.params(use_target=True)
            target_mean = cartpole_step(
                obs.unsqueeze(0), actions.unsqueeze(0), mt[:, None, None], lt[:, None, None]
            )
            return target_mean + ens.noise_std * torch.randn(target_mean.shape, generator=generator)

    def member_parameters(self) -> Iterable[torch.Tensor]:
        """Not defined: the L2 loss is not one of :data:`PHYSICS_LOSSES`.

        :raises NotImplementedError: always
        """
        raise NotImplementedError(f"the physics ensemble trains with {', '.join(PHYSICS_LOSSES)} only")

    def probe_means(self, inputs: PhysicsInputs, scale: float, generator: torch.Generator) -> torch.Tensor:
        """Not defined: the FDIV loss is not one of :data:`PHYSICS_LOSSES`.

        :param inputs: unused
        :param scale: unused
        :param generator: unused
        :raises NotImplementedError: always
        """
        raise NotImplementedError(f"the physics ensemble trains with {', '.join(PHYSICS_LOSSES)} only")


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
    :param loss: ``"nll"`` or ``"uduc"`` with the flat options below, or a loss object
        (:class:`~sb3_uduc.dynamics.losses.NLL`, :class:`~sb3_uduc.dynamics.losses.UDUC`; the flat options then
        stay ``None``)
    :param uduc_tau: temperature tau of the UDUC loss (> 0; ``None``: 1)
    :param reg_coef: coefficient of UDUC's log-sum-exp term (``None``: 1 = Eq. 3 exactly; ``"nll"`` has none)
    :param self_regularization: include each member's own target sample in its contrast set (``None``: yes)
    :param nll_reduction: NLL reduction over the 4 state dims (``"mean"`` or ``"sum"``; ``None``: mean); sets
        UDUC's scale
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
        loss: str | Loss = "uduc",
        uduc_tau: float | None = None,
        reg_coef: float | None = None,
        self_regularization: bool | None = None,
        nll_reduction: str | None = None,
        target_rho: float = 0.01,
        lr: float = 1e-3,
        batch_size: int = 32,
        epochs: int = 50,
        bootstrap: bool = True,
        seed: int | None = None,
    ) -> None:
        name = loss.name if isinstance(loss, Loss) else loss
        if name not in PHYSICS_LOSSES:
            raise ValueError(f"unknown loss {name!r}; valid choices: {', '.join(PHYSICS_LOSSES)}")
        if reg_coef is None and name == "uduc" and not isinstance(loss, Loss):
            reg_coef = 1.0  # Eq. 3 exactly (the neural trainer's default is Table 5's)
        self.loss: Loss = build_loss(
            loss,
            reg_coef=reg_coef,
            uduc_tau=uduc_tau,
            self_regularization=self_regularization,
            nll_reduction=nll_reduction,
        )
        if batch_size < 1 or epochs < 0:
            raise ValueError(f"need batch_size >= 1 and epochs >= 0, got {batch_size}, {epochs}")
        if not 0.0 <= target_rho <= 1.0:
            raise ValueError(f"target_rho must be in [0, 1], got {target_rho!r}")
        if not ensemble.log_mass.requires_grad:
            raise ValueError(
                "this ensemble is fixed (learnable=False); the single/uniform baselines are not trained"
            )
        self.ensemble = ensemble
        self.target_rho = float(target_rho)
        self.batch_size = int(batch_size)
        self.epochs = int(epochs)
        self.bootstrap = bool(bootstrap)
        self.optimizer = torch.optim.Adam(ensemble.ordered_parameters(), lr=lr)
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
        terms = self.loss.terms(PhysicsLossModel(ens), (obs, actions), next_obs, self.generator)
        reg = terms.regularizer
        return terms.per_row, torch.zeros_like(terms.per_row) if reg is None else reg

    def _step(self, batch: tuple[torch.Tensor, torch.Tensor, torch.Tensor]) -> dict[str, float]:
        """One gradient step on a minibatch ``(obs, actions, next_obs)`` (``[B, n, .]``), then the Polyak update.

        :param batch: every member's rows
        :return: ``train_loss`` (per member and row) and ``regularizer`` (per row) of the batch
        """
        per_row, reg_rows = self.loss_terms(*batch)
        loss = per_row.mean(dim=1).sum()
        gradient_step(self.ensemble, self.optimizer, loss, target_rho=self.target_rho)
        return {
            "train_loss": float(loss.detach()) / self.ensemble.ensemble_size,
            "regularizer": float(reg_rows.detach().mean()),
        }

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

        def epoch_batches() -> Iterator[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
            order = rows[:, torch.randperm(n, generator=self.generator)]  # one order, every member its rows
            for start in range(0, n, self.batch_size):
                idx = order[:, start : start + self.batch_size]  # [B, n_batch]
                yield o[idx], a[idx], o2[idx]

        _, steps, stats = run_epochs(epoch_batches, self._step, max_epochs=self.epochs)
        self.n_updates += 1
        with torch.no_grad():
            nll = gaussian_nll(
                self.ensemble.member_means(o, a), self.ensemble.logvar, o2, self.loss.reduction
            )
        return {
            "train_loss": stats.get("train_loss", 0.0),
            "regularizer": stats.get("regularizer", 0.0),
            "data_nll": float(nll.mean()),
            "grad_steps": float(steps),
        }
