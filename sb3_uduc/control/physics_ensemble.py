"""Physics-parameter ensemble for the cart-pole study (paper Sec. 4.3): B copies of the task's own equations.

Member ``b`` is ``f_b(s' | s, a) = N(cartpole_step(s, a; m_b, l_b), noise_std^2 I)``: the very step function of
``UDUC/CartpoleBalance-v0`` (:func:`sb3_uduc.envs.cartpole.cartpole_step`, in torch) with its own learnable
pole mass ``m_b`` and FULL pole length ``l_b`` (learned as ``log m_b``, ``log l_b`` so they stay positive), and
the task's fixed process noise as its (not learned) variance. It follows the ``ProbabilisticEnsemble.predict``
contract of docs/ARCHITECTURE.md, so :class:`~sb3_uduc.control.cem.CEMPlanner` can drive it, and the
:class:`~sb3_uduc.dynamics.epoch_loop.TrainableEnsemble` protocol (``ensemble_size``, ``ordered_parameters``,
``update_target``), so the library's training loop can train it.

:class:`~sb3_uduc.control.physics_trainer.PhysicsEnsembleTrainer` fits it with the NLL or the UDUC loss.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from sb3_uduc.envs.cartpole import (
    CART_MASS,
    DT,
    FORCE_MAG,
    NOISE_STD,
    NOMINAL_POLE_LENGTH,
    NOMINAL_POLE_MASS,
    THETA_THRESHOLD,
    X_THRESHOLD,
    cartpole_accelerations,
    cartpole_reward,
    cartpole_step,
    cartpole_terminated,
    validate_cartpole_params,
)

__all__ = ["CartpolePhysicsEnsemble"]


class CartpolePhysicsEnsemble(nn.Module):
    """B cart-pole models with learnable ``(m_b, l_b)`` (log space) and the fixed process noise as variance.

    :param pole_mass: ``[B]`` initial pole masses (> 0)
    :param pole_length: ``[B]`` initial FULL pole lengths (> 0)
    :param noise_std: std of each member's Gaussian (the task's fixed process noise), > 0
    :param learnable: whether the parameters get gradients (False for the fixed "single"/"uniform" baselines)
    """

    obs_dim = 4
    act_dim = 1
    #: the region where the task terminates; :meth:`sequence_returns` applies it without a callback
    termination_fn = staticmethod(cartpole_terminated)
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

    def ordered_parameters(self) -> list[nn.Parameter]:
        """The learnable parameters in a fixed order, ``[log_mass, log_length]`` (the trainer's optimizer's).

        :return: the two ``[B]`` parameters
        """
        return [self.log_mass, self.log_length]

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

    @torch.no_grad()
    def sequence_returns(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        use_target: bool = False,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
        terminate: bool = True,
        member_idx: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted returns of action sequences: :meth:`predict` applied ``H`` times, fused (the CEM's hot loop).

        The same trajectory sampling as calling :meth:`predict` once per step (a uniformly random member per
        row and step, then that member's Gaussian), in one pass that keeps the four state components as
        contiguous rows, gathers each step's per-member constants by ``index_select`` and draws every step's
        members in one call, which makes the CEM's control step faster than the step-by-step loop
        (``benchmarks/cem_rollout.py``; BENCHMARKS.md, "CEM-MPC rollout"). The arithmetic is ``cartpole_step``'s,
        operation for operation; only the order of the random draws differs (all members first, then each
        step's noise), so for given ``member_idx`` it equals the loop bit for bit, noise included when the
        generator states match (tests pin both).

        :param obs: ``[N, 4]`` start states
        :param actions: ``[N, H, 1]`` action sequences
        :param use_target: roll out the target parameters
        :param deterministic: use the members' means (no process noise)
        :param generator: torch generator of the member draws and the noise
        :param terminate: count the reward 1 only while the particle has not yet left the upright region
            (the task terminates there: :attr:`termination_fn`); ``False`` counts every upright step
        :param member_idx: ``[H, N]`` member of each row at each step; ``None`` draws them uniformly
        :return: ``([N] returns, [N, 4] final states)``
        """
        n, horizon = obs.shape[0], actions.shape[1]
        if actions.shape != (n, horizon, 1) or obs.shape != (n, 4):
            raise ValueError(
                f"need obs [N, 4] and actions [N, H, 1], got {tuple(obs.shape)}, {tuple(actions.shape)}"
            )
        mass, length = self.params(use_target)
        half = length * 0.5
        # per-member constants, gathered per step: the very operands cartpole_step computes per row
        consts = torch.stack([mass, half, CART_MASS + mass, mass * half])  # [4, B]
        if member_idx is None:
            member_idx = torch.randint(self.ensemble_size, (horizon, n), generator=generator)
        force = FORCE_MAG * actions[..., 0].clamp(-1.0, 1.0).T.contiguous()  # [H, N]
        state = obs.T.contiguous()  # [4, N]: each component a contiguous row
        x_dot, theta, theta_dot = state[1], state[2], state[3]
        limits = torch.tensor([[X_THRESHOLD], [THETA_THRESHOLD]], dtype=obs.dtype)
        upright = torch.empty((horizon, n), dtype=torch.bool)  # upright[t]: (still) upright after step t
        for t in range(horizon):  # the horizon is sequential; the rows are one batch
            m, h, total, pml = consts.index_select(1, member_idx[t]).unbind(0)
            x_acc, theta_acc = cartpole_accelerations(
                torch.sin(theta), torch.cos(theta), theta_dot, force[t], m, h, total, pml
            )
            state += torch.stack([x_dot, x_acc, theta_dot, theta_acc]).mul_(DT)  # Euler, all four at once
            if not deterministic:
                state += torch.normal(0.0, self.noise_std, (4, n), generator=generator, dtype=obs.dtype)
            # cartpole_terminated's test, negated: |x| <= 2.4 and |theta| <= 12 deg
            torch.all(state[0::2].abs() <= limits, dim=0, out=upright[t])
            if terminate and t > 0:
                upright[t] &= upright[t - 1]
        return upright.sum(dim=0, dtype=obs.dtype), state.T
