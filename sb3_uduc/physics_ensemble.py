"""Physics-parameter ensemble for the cart-pole study (paper Sec. 4.3): B copies of the task's own equations.

Member ``b`` is ``f_b(s' | s, a) = N(cartpole_step(s, a; m_b, l_b), noise_std^2 I)``: the very step function of
``UDUC/CartpoleBalance-v0`` (:func:`sb3_uduc.envs.cartpole.cartpole_step`, in torch) with its own learnable
pole mass ``m_b`` and FULL pole length ``l_b`` (learned as ``log m_b``, ``log l_b`` so they stay positive), and
the task's fixed process noise as its (not learned) variance. It follows the ``ProbabilisticEnsemble.predict``
contract of docs/ARCHITECTURE.md, so :class:`~sb3_uduc.control.cem.CEMPlanner` can drive it.

:class:`PhysicsEnsembleTrainer` fits it with the shared losses of :mod:`sb3_uduc.dynamics.losses`:
``"nll"`` (:func:`gaussian_nll`, the paper's "ensemble") or ``"uduc"`` (:func:`uduc_loss`: temperature ``tau``,
self-regularization, negatives sampled from Polyak-averaged target copies of the parameters).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from sb3_uduc.dynamics.losses import gaussian_nll, uduc_loss
from sb3_uduc.envs.cartpole import (
    NOISE_STD,
    NOMINAL_POLE_LENGTH,
    NOMINAL_POLE_MASS,
    cartpole_reward,
    cartpole_step,
    validate_cartpole_params,
)

__all__ = ["PHYSICS_LOSSES", "CartpolePhysicsEnsemble", "PhysicsEnsembleTrainer"]

#: Losses accepted by :class:`PhysicsEnsembleTrainer`.
PHYSICS_LOSSES: tuple[str, ...] = ("nll", "uduc")


class CartpolePhysicsEnsemble(nn.Module):
    """B cart-pole models with learnable ``(m_b, l_b)`` (log space) and the fixed process noise as variance.

    :param pole_mass: ``[B]`` initial pole masses (> 0)
    :param pole_length: ``[B]`` initial FULL pole lengths (> 0)
    :param noise_std: std of each member's Gaussian (the task's fixed process noise), > 0
    :param learnable: whether the parameters get gradients (False for the fixed "single"/"uniform" baselines)
    """

    obs_dim = 4
    act_dim = 1
    target_log_mass: torch.Tensor
    target_log_length: torch.Tensor
    logvar: torch.Tensor

    def __init__(
        self,
        pole_mass: Sequence[float] | np.ndarray,
        pole_length: Sequence[float] | np.ndarray,
        noise_std: float = NOISE_STD,
        learnable: bool = True,
    ) -> None:
        super().__init__()
        mass = np.asarray(pole_mass, dtype=np.float64).reshape(-1)
        length = np.asarray(pole_length, dtype=np.float64).reshape(-1)
        if mass.shape != length.shape or mass.size == 0:
            raise ValueError(
                f"pole_mass and pole_length must be [B] with B >= 1, got {mass.shape}, {length.shape}"
            )
        validate_cartpole_params(mass, length)
        if not (math.isfinite(noise_std) and noise_std > 0):
            raise ValueError(f"noise_std must be > 0 (it is the members' std), got {noise_std!r}")
        self.noise_std = float(noise_std)
        log_m = torch.tensor(np.log(mass), dtype=torch.float32)
        log_l = torch.tensor(np.log(length), dtype=torch.float32)
        self.log_mass = nn.Parameter(log_m.clone(), requires_grad=learnable)
        self.log_length = nn.Parameter(log_l.clone(), requires_grad=learnable)
        self.register_buffer("target_log_mass", log_m.clone())
        self.register_buffer("target_log_length", log_l.clone())
        self.register_buffer("logvar", torch.full((self.obs_dim,), 2.0 * math.log(self.noise_std)))

    # ------------------------------------------------------------------ constructors of the paper's methods
    @classmethod
    def random_init(
        cls,
        ensemble_size: int = 9,
        spread: float = 2.0,
        center: tuple[float, float] = (NOMINAL_POLE_MASS, NOMINAL_POLE_LENGTH),
        seed: int | None = None,
        **kwargs: Any,
    ) -> CartpolePhysicsEnsemble:
        """Learnable members drawn log-uniformly in ``[center / spread, center * spread]`` (both parameters).

        :param ensemble_size: B
        :param spread: factor (>= 1) of the initial box around ``center``
        :param center: ``(pole_mass, pole_length)`` around which members start
        :param seed: numpy seed of the draw
        :param kwargs: constructor keyword arguments (``noise_std``)
        :return: the ensemble
        """
        if ensemble_size < 1 or not spread >= 1.0:
            raise ValueError(f"need ensemble_size >= 1 and spread >= 1, got {ensemble_size!r}, {spread!r}")
        rng = np.random.default_rng(seed)
        u = rng.uniform(-1.0, 1.0, size=(2, ensemble_size)) * math.log(spread)
        return cls(center[0] * np.exp(u[0]), center[1] * np.exp(u[1]), learnable=True, **kwargs)

    @classmethod
    def single(
        cls,
        ensemble_size: int = 9,
        center: tuple[float, float] = (NOMINAL_POLE_MASS, NOMINAL_POLE_LENGTH),
        **kwargs: Any,
    ) -> CartpolePhysicsEnsemble:
        """The paper's "single" baseline: all members fixed at the training parameters.

        :param ensemble_size: B
        :param center: the training ``(pole_mass, pole_length)``
        :param kwargs: constructor keyword arguments (``noise_std``)
        :return: the (non-learnable) ensemble
        """
        ones = np.ones(ensemble_size)
        return cls(center[0] * ones, center[1] * ones, learnable=False, **kwargs)

    @classmethod
    def uniform(
        cls,
        ensemble_size: int = 9,
        factor: float = 2.0,
        center: tuple[float, float] = (NOMINAL_POLE_MASS, NOMINAL_POLE_LENGTH),
        **kwargs: Any,
    ) -> CartpolePhysicsEnsemble:
        """The paper's "uniform" baseline: a ``k x k`` grid (``B = k^2``), log-evenly spaced in
        ``[center / factor, center * factor]`` for both parameters, centred on the training parameters.

        :param ensemble_size: B, a perfect square (9 -> 3 x 3)
        :param factor: half-width of the grid as a factor (> 1)
        :param center: the training ``(pole_mass, pole_length)``
        :param kwargs: constructor keyword arguments (``noise_std``)
        :return: the (non-learnable) ensemble
        """
        k = round(math.sqrt(ensemble_size))
        if k * k != ensemble_size or not factor > 1.0:
            raise ValueError(
                f"uniform needs a square ensemble_size (4, 9, 16, ...) and factor > 1, got {ensemble_size}, {factor}"
            )
        axis = np.exp(np.linspace(-math.log(factor), math.log(factor), k)) if k > 1 else np.ones(1)
        mm, ll = np.meshgrid(center[0] * axis, center[1] * axis, indexing="ij")
        return cls(mm.ravel(), ll.ravel(), learnable=False, **kwargs)

    # ------------------------------------------------------------------ parameters
    @property
    def ensemble_size(self) -> int:
        """Number of members B."""
        return int(self.log_mass.shape[0])

    def params(self, use_target: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """``([B] pole masses, [B] full pole lengths)`` of the online (or target) parameters.

        :param use_target: the Polyak-averaged target copies instead of the online parameters
        :return: masses and lengths (positive by construction)
        """
        if use_target:
            return self.target_log_mass.exp(), self.target_log_length.exp()
        return self.log_mass.exp(), self.log_length.exp()

    def numpy_params(self, use_target: bool = False) -> np.ndarray:
        """``[B, 2]`` array of ``(pole_mass, pole_length)`` per member.

        :param use_target: report the target copies
        :return: float64 array
        """
        mass, length = self.params(use_target)
        return torch.stack([mass, length], dim=-1).detach().double().numpy()

    @torch.no_grad()
    def update_target(self, rho: float) -> None:
        """Polyak update of the targets: ``target <- (1 - rho) target + rho online`` (in log space).

        :param rho: update rate in [0, 1] (1 copies the online parameters)
        """
        if not 0.0 <= rho <= 1.0:
            raise ValueError(f"rho must be in [0, 1], got {rho!r}")
        self.target_log_mass.lerp_(self.log_mass, rho)
        self.target_log_length.lerp_(self.log_length, rho)

    # ------------------------------------------------------------------ predictions
    def member_means(
        self, obs: torch.Tensor, actions: torch.Tensor, use_target: bool = False
    ) -> torch.Tensor:
        """Mean next state of every member at every row.

        :param obs: ``[N, 4]`` states
        :param actions: ``[N, 1]`` actions
        :param use_target: use the target parameters
        :return: ``[B, N, 4]``
        """
        mass, length = self.params(use_target)
        return cartpole_step(obs.unsqueeze(0), actions.unsqueeze(0), mass[:, None], length[:, None])

    def predict(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        member_idx: torch.Tensor | None = None,
        use_target: bool = False,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Next state and reward with one member per row (trajectory sampling).

        :param obs: ``[N, 4]`` states
        :param actions: ``[N, 1]`` actions
        :param member_idx: ``[N]`` member of each row; ``None`` draws a uniformly random member per row
        :param use_target: use the target parameters (what the paper's controller rolls out)
        :param deterministic: return the member's mean instead of a sample of its Gaussian
        :param generator: torch generator for the member draw and the noise
        :return: ``([N, 4] next states, [N] rewards)`` (reward 1 while upright, else 0)
        """
        m_all, l_all = self.params(use_target)
        if member_idx is None:
            member_idx = torch.randint(self.ensemble_size, (obs.shape[0],), generator=generator)
        noise = None
        if not deterministic:
            # drawn component-major ([4, N] transposed) to match cartpole_step's memory layout
            noise = self.noise_std * torch.randn(obs.shape[::-1], generator=generator, dtype=obs.dtype).T
        next_obs = cartpole_step(obs, actions, m_all[member_idx], l_all[member_idx], noise)
        return next_obs, cartpole_reward(next_obs)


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
