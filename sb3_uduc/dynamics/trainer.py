"""Trainer for :class:`~sb3_uduc.dynamics.ensemble.ProbabilisticEnsemble`: bootstrap, holdout, early stopping.

The loss is chosen by name (:data:`~sb3_uduc.dynamics.losses.LOSS_NAMES`):

- ``"nll"``: plain MBPO, the Gaussian NLL of Eq. 1 only;
- ``"l2"``: NLL + ``reg_coef * ||theta_b||`` (the Euclidean norm of member ``b``'s MLP weights and biases);
- ``"fdiv"``: NLL + ``reg_coef * fdiv_regularizer`` on mean predictions at inputs drawn from a widened
  Gaussian (``fdiv_noise_scale`` times the data's std, around the data's mean);
- ``"uduc"``: Eq. 3 with one sample from every member's target network per row.

Every member's total loss also carries the log-variance bound penalty; members' losses are summed, so each
member's gradient is independent of the ensemble size.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from torch import Tensor

from sb3_uduc.dynamics.ensemble import ArrayOrTensor, ProbabilisticEnsemble
from sb3_uduc.dynamics.losses import (
    LOSS_NAMES,
    REDUCTIONS,
    fdiv_regularizer,
    gaussian_nll,
    l2_penalty,
    uduc_loss,
)

#: Regularization coefficients of Table 5 (``DEFAULT_REG_COEF[task][loss]``); "nll" (plain MBPO) has none.
DEFAULT_REG_COEF: dict[str, dict[str, float]] = {
    "WalkerStand": {"nll": 0.0, "l2": 1e-1, "fdiv": 1e-2, "uduc": 1e-2},
    "WalkerWalk": {"nll": 0.0, "l2": 1e-2, "fdiv": 1e-3, "uduc": 1e-3},
    "HumanoidWalk": {"nll": 0.0, "l2": 1e-2, "fdiv": 1e-4, "uduc": 1e-3},
}
#: Used when neither ``reg_coef`` nor ``task`` is given: the per-loss median over Table 5's three tasks
#: (which is the walker_walk row).
FALLBACK_REG_COEF: dict[str, float] = {"nll": 0.0, "l2": 1e-2, "fdiv": 1e-3, "uduc": 1e-3}

BOOTSTRAP_MODES: tuple[str, ...] = ("weights", "resample", "none")
TARGET_UPDATE_MODES: tuple[str, ...] = ("step", "round")
HOLDOUT_METRICS: tuple[str, ...] = ("mse", "nll")


class NonFiniteLossError(ValueError):
    """A training step produced a non-finite loss or gradient; the step was refused (weights unchanged)."""


def _task_key(task: str) -> str:
    """``"UDUC/WalkerStand-thigh0.4-v0"``, ``"walker_stand"``, ``"WalkerStand"`` -> ``"walkerstand"``."""
    base = task.split("/")[-1].split("-")[0]
    return "".join(ch for ch in base.lower() if ch.isalnum())


def default_reg_coef(task: str, loss: str) -> float:
    """Table 5's regularization coefficient for a task and loss.

    :param task: task name (``"WalkerStand"``, ``"walker_stand"`` or a UDUC env ID).
    :param loss: one of :data:`~sb3_uduc.dynamics.losses.LOSS_NAMES`.
    :return: the coefficient (0 for ``"nll"``).
    """
    if loss not in LOSS_NAMES:
        raise KeyError(f"Unknown loss {loss!r}; valid choices: {', '.join(LOSS_NAMES)}")
    by_key = {_task_key(name): row for name, row in DEFAULT_REG_COEF.items()}
    key = _task_key(task)
    if key not in by_key:
        raise KeyError(
            f"No Table-5 coefficient for task {task!r}; valid tasks: {', '.join(DEFAULT_REG_COEF)}"
        )
    return by_key[key][loss]


def _make_adam(params: list[torch.nn.Parameter], lr: float, weight_decay: float) -> torch.optim.Adam:
    """Adam with the fused kernel where this torch build has it (CPU and CUDA; ~2.5x faster step on CPU)."""
    try:
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay, fused=True)
    except (RuntimeError, TypeError):  # pragma: no cover - device/dtype without a fused kernel
        return torch.optim.Adam(params, lr=lr, weight_decay=weight_decay)


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"Unknown {name} {value!r}; valid choices: {', '.join(choices)}")


class EnsembleTrainer:
    """Fits a :class:`ProbabilisticEnsemble` on transitions with one of the NLL / L2 / FDIV / UDUC losses.

    Each call to :meth:`fit` is one training round: it refits the input normalizer (and, with
    ``target_normalization``, the output standardization), splits off a holdout set (``holdout_ratio`` of the
    rows, at most ``max_holdout``), draws a fresh bootstrap per member from the remaining rows and trains with
    Adam on mini-batches of ``batch_size`` rows per member until the holdout score (``holdout_metric``) has not
    improved by a relative ``improvement_threshold`` for ``patience`` epochs (or ``max_epochs`` /
    ``max_steps`` are reached). Each member's best weights (by its own holdout score, any improvement counts;
    the threshold only drives early stopping) are restored at the end; ``num_elites`` optionally picks the
    best members for random-member prediction.

    Early stopping compares each epoch with the score at the last *significant* improvement (as MBPO's
    ``_save_best`` and mbrl-lib do), not with the running best: a model that improves steadily by less than
    ``improvement_threshold`` per epoch keeps training until its gains since the last reset add up to the
    threshold. With ``reset_best_per_round`` (default, MBPO) a round's best score starts empty, so the round
    always keeps its own training: the previous weights' score on a freshly drawn holdout set is not a fair
    reference, since those weights were trained on most of its rows.

    Bootstrap (``bootstrap``):

    - ``"weights"`` (default): all members see the same mini-batch rows, and member ``b`` weights row ``i`` by
      its bootstrap multiplicity (how often ``i`` was drawn with replacement into ``D_b``), as bootstrapped DQN
      does with masks. Same objective as training on ``D_b``; it lets one target forward pass give every member
      a sample from every target network at the same ``(s, a)``, which Eq. 3 needs.
    - ``"resample"``: every member gets its own mini-batch from ``D_b``. UDUC then evaluates all target
      networks on every member's rows (``B`` times the target cost).
    - ``"none"``: no bootstrap (all members train on the same data).

    :param ensemble: the ensemble to train.
    :param loss: ``"nll"``, ``"l2"``, ``"fdiv"`` or ``"uduc"``.
    :param reg_coef: regularization coefficient ``lambda`` (must be ``None`` or 0 for ``"nll"``); ``None``:
        Table 5's value for ``task``, else :data:`FALLBACK_REG_COEF`.
    :param uduc_tau: UDUC temperature ``tau``.
    :param self_regularization: include each member's own target sample in its UDUC contrast set.
    :param target_rho: Polyak rate ``rho`` of the target update ``theta_bar <- rho theta + (1 - rho) theta_bar``.
    :param target_update: ``"step"`` (after every gradient step, MoCo style; default) or ``"round"`` (once per
        :meth:`fit`, Algorithm 1 line 9).
    :param nll_reduction: reduction of the NLL over output dims, ``"mean"`` (default) or ``"sum"`` (Eq. 1
        literally). It sets the scale of ``L_PE`` and so UDUC's effective temperature.
    :param lr: Adam learning rate.
    :param weight_decay: Adam weight decay (0: the regularizers are the losses above).
    :param batch_size: rows per member per gradient step.
    :param holdout_ratio: fraction of rows held out for early stopping.
    :param max_holdout: cap on the number of holdout rows.
    :param patience: epochs without improvement before stopping.
    :param improvement_threshold: relative holdout improvement that resets the patience counter (any
        improvement, however small, still updates the kept best weights).
    :param max_epochs: cap on epochs per :meth:`fit` (``None``: until early stopping).
    :param max_steps: cap on gradient steps per :meth:`fit` (``None``: no cap).
    :param num_elites: number of elite members kept for random-member prediction (``None``: all).
    :param bootstrap: ``"weights"``, ``"resample"`` or ``"none"`` (see above).
    :param fdiv_noise_scale: FDIV inputs are drawn from ``N(data mean, (scale * data std)^2)``.
    :param holdout_metric: early-stopping score, ``"mse"`` of the mean or ``"nll"``.
    :param max_grad_norm: clip the global gradient norm (``None``: no clipping, the norm is still logged).
    :param target_normalization: standardize the regression targets per output dimension (mean and std of the
        round's data, undone in :meth:`ProbabilisticEnsemble.predict`); without it the raw targets are fitted
        (the walker's velocity deltas have std 6-10, which leaves a freshly initialised model on a plateau for
        hundreds of steps).
    :param reset_best_per_round: start every round's best score empty (MBPO); ``False`` scores the round's
        starting weights first and restores them when no epoch beats them.
    :param task: task name used to look up Table 5 when ``reg_coef`` is ``None``.
    :param seed: seed of the trainer's random generator (bootstrap, batches, samples).
    :param progress: show a rich progress bar over epochs.
    """

    def __init__(
        self,
        ensemble: ProbabilisticEnsemble,
        loss: str = "uduc",
        reg_coef: float | None = None,
        uduc_tau: float = 1.0,
        self_regularization: bool = True,
        target_rho: float = 0.01,
        target_update: str = "step",
        nll_reduction: str = "mean",
        lr: float = 3e-4,
        weight_decay: float = 0.0,
        batch_size: int = 256,
        holdout_ratio: float = 0.2,
        max_holdout: int = 5000,
        patience: int = 5,
        improvement_threshold: float = 0.01,
        max_epochs: int | None = None,
        max_steps: int | None = None,
        num_elites: int | None = None,
        bootstrap: str = "weights",
        fdiv_noise_scale: float = 5.0,
        holdout_metric: str = "mse",
        max_grad_norm: float | None = None,
        target_normalization: bool = True,
        reset_best_per_round: bool = True,
        task: str | None = None,
        seed: int | None = None,
        progress: bool = False,
    ) -> None:
        if not isinstance(ensemble, ProbabilisticEnsemble):
            raise TypeError(f"ensemble must be a ProbabilisticEnsemble, got {type(ensemble).__name__}")
        _check_choice("loss", loss, LOSS_NAMES)
        _check_choice("nll_reduction", nll_reduction, REDUCTIONS)
        _check_choice("target_update", target_update, TARGET_UPDATE_MODES)
        _check_choice("bootstrap", bootstrap, BOOTSTRAP_MODES)
        _check_choice("holdout_metric", holdout_metric, HOLDOUT_METRICS)
        if reg_coef is None:
            reg_coef = default_reg_coef(task, loss) if task is not None else FALLBACK_REG_COEF[loss]
        if loss == "nll" and reg_coef != 0:
            raise ValueError(f"loss='nll' has no regularizer; reg_coef must be None or 0, got {reg_coef}")
        if reg_coef < 0:
            raise ValueError(f"reg_coef must be >= 0, got {reg_coef}")
        if uduc_tau <= 0:
            raise ValueError(f"uduc_tau must be > 0, got {uduc_tau}")
        if not 0.0 <= target_rho <= 1.0:
            raise ValueError(f"target_rho must be in [0, 1], got {target_rho}")
        if batch_size < 1 or patience < 1 or max_holdout < 0:
            raise ValueError(
                f"need batch_size >= 1, patience >= 1, max_holdout >= 0; got {batch_size}, {patience}, {max_holdout}"
            )
        if not 0.0 <= holdout_ratio < 1.0:
            raise ValueError(f"holdout_ratio must be in [0, 1), got {holdout_ratio}")
        if num_elites is not None and not 1 <= num_elites <= ensemble.ensemble_size:
            raise ValueError(f"num_elites must be in [1, {ensemble.ensemble_size}] or None, got {num_elites}")
        self.ensemble = ensemble
        self.loss = loss
        self.reg_coef = float(reg_coef)
        self.uduc_tau = float(uduc_tau)
        self.self_regularization = bool(self_regularization)
        self.target_rho = float(target_rho)
        self.target_update = target_update
        self.nll_reduction = nll_reduction
        self.batch_size = int(batch_size)
        self.holdout_ratio = float(holdout_ratio)
        self.max_holdout = int(max_holdout)
        self.patience = int(patience)
        self.improvement_threshold = float(improvement_threshold)
        self.max_epochs = max_epochs
        self.max_steps = max_steps
        self.num_elites = num_elites
        self.bootstrap = bootstrap
        self.fdiv_noise_scale = float(fdiv_noise_scale)
        self.holdout_metric = holdout_metric
        self.max_grad_norm = max_grad_norm
        self.target_normalization = bool(target_normalization)
        self.reset_best_per_round = bool(reset_best_per_round)
        self.progress = progress
        #: per-output-dimension held-out R^2 of the last :meth:`fit` (``[obs_dim + 1]``, delta obs then reward)
        self.last_r2: Tensor | None = None
        self.optimizer = _make_adam(ensemble.ordered_parameters(), lr=lr, weight_decay=weight_decay)
        self.generator = torch.Generator(device=ensemble.device)
        if seed is not None:
            self.generator.manual_seed(int(seed))
        else:
            self.generator.seed()
        self.num_updates = 0  # total gradient steps over all rounds
        self.num_rounds = 0

    # ------------------------------------------------------------------ input handling
    def _to_tensor(self, value: ArrayOrTensor, name: str) -> Tensor:
        if isinstance(value, np.ndarray):
            value = torch.as_tensor(value)
        if not isinstance(value, Tensor):
            raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(value).__name__}")
        tensor = value.detach().to(device=self.ensemble.device, dtype=torch.float32)
        if not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            raise ValueError(f"{name} contains {bad} non-finite value(s) (NaN or inf); clean the data first")
        return tensor

    def _check_inputs(
        self, obs: ArrayOrTensor, actions: ArrayOrTensor, next_obs: ArrayOrTensor, rewards: ArrayOrTensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        ens = self.ensemble
        shapes = {
            k: tuple(np.shape(v)) for k, v in (("obs", obs), ("actions", actions), ("next_obs", next_obs))
        }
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
        return (
            self._to_tensor(obs, "obs"),
            self._to_tensor(actions, "actions"),
            self._to_tensor(next_obs, "next_obs"),
            self._to_tensor(rewards, "rewards").reshape(n),
        )

    # ------------------------------------------------------------------ one gradient step
    def _loss(self, x: Tensor, y: Tensor, w: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """Total loss (summed over members) for inputs ``x`` ([N, in] shared or [B, N, in]), targets and weights."""
        ens = self.ensemble
        mean, logvar = ens(x)
        extra: Tensor | float = 0.0
        if self.loss == "uduc":
            with torch.no_grad():
                if x.dim() == 2:
                    t_mean, t_logvar = ens(x, use_target=True)  # [J=B, N, D]
                else:
                    flat = x.reshape(-1, x.shape[-1])  # every target on every member's rows
                    t_mean, t_logvar = ens(flat, use_target=True)
                    t_mean = t_mean.reshape(ens.ensemble_size, *x.shape[:2], -1)
                    t_logvar = t_logvar.reshape_as(t_mean)
                noise = torch.randn(t_mean.shape, device=t_mean.device, generator=self.generator)
                negatives = torch.addcmul(t_mean, torch.exp(0.5 * t_logvar), noise)
            per_row, reg = uduc_loss(
                mean,
                logvar,
                y,
                negatives,
                tau=self.uduc_tau,
                reg_coef=self.reg_coef,
                self_regularization=self.self_regularization,
                reduction=self.nll_reduction,
            )
            nll = (per_row - self.reg_coef * reg).detach()  # the L_PE(s') part
            reg_value = (w * reg.detach()).mean(dim=1)
        else:
            per_row = gaussian_nll(mean, logvar, y, self.nll_reduction)
            nll = per_row.detach()
            if self.loss == "l2":
                reg_b = l2_penalty(ens.network_parameters(), per_member=True)
                extra = self.reg_coef * reg_b
                reg_value = reg_b.detach()
            elif self.loss == "fdiv":
                shape = (x.shape[-2], ens.in_dim)  # as many points as rows per member
                x_tilde = self.fdiv_noise_scale * torch.randn(
                    shape, device=x.device, generator=self.generator
                )
                reg_b = fdiv_regularizer(ens(x_tilde)[0], reduction=self.nll_reduction)
                extra = self.reg_coef * reg_b
                reg_value = reg_b.detach()
            else:
                reg_value = torch.zeros(ens.ensemble_size, device=x.device)
        member_loss = (w * per_row).mean(dim=1) + extra + ens.logvar_bound_penalty()
        stats = {"loss": member_loss.detach(), "nll": (w * nll).mean(dim=1), "regularizer": reg_value}
        return member_loss.sum(), stats

    def _step(self, x: Tensor, y: Tensor, w: Tensor) -> dict[str, Tensor]:
        total, stats = self._loss(x, y, w)
        if not bool(torch.isfinite(total)):
            raise NonFiniteLossError(
                f"non-finite {self.loss} loss ({float(total.detach())}) at gradient step {self.num_updates}; the step was "
                "refused and the weights are unchanged. Check the data scale, lower lr, or reg_coef / uduc_tau."
            )
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        params = self.ensemble.ordered_parameters()
        max_norm = self.max_grad_norm if self.max_grad_norm is not None else math.inf
        grad_norm = torch.nn.utils.clip_grad_norm_(params, max_norm)
        if not bool(torch.isfinite(grad_norm)):
            self.optimizer.zero_grad(set_to_none=True)
            raise NonFiniteLossError(
                f"non-finite gradient norm ({float(grad_norm)}) at gradient step {self.num_updates}; the step was "
                "refused and the weights are unchanged. Lower lr or set max_grad_norm."
            )
        self.optimizer.step()
        self.num_updates += 1
        if self.target_update == "step":
            self.ensemble.update_target(self.target_rho)
        stats["grad_norm"] = grad_norm.detach()
        return stats

    # ------------------------------------------------------------------ evaluation
    @torch.no_grad()
    def evaluate(self, x: Tensor, y: Tensor, chunk: int = 10_000) -> dict[str, Tensor]:
        """Per-member holdout scores on normalized inputs ``x [N, in]`` and targets ``y [N, D]``.

        :param x: normalized inputs.
        :param y: targets ``[delta obs, reward]``.
        :param chunk: rows per forward pass.
        :return: dict of ``[B]`` tensors ``mse``, ``nll``, ``logvar`` and a scalar ``disagreement`` (variance
            of the members' means across members, averaged over rows and output dims).
        """
        n_members = self.ensemble.ensemble_size
        sums = {k: torch.zeros(n_members, device=x.device) for k in ("mse", "nll", "logvar")}
        disagreement = torch.zeros((), device=x.device)
        for start in range(0, x.shape[0], chunk):
            xc, yc = x[start : start + chunk], y[start : start + chunk]
            mean, logvar = self.ensemble(xc)
            sums["mse"] += (mean - yc).square().mean(dim=-1).sum(dim=1)
            sums["nll"] += gaussian_nll(mean, logvar, yc, self.nll_reduction).sum(dim=1)
            sums["logvar"] += logvar.mean(dim=-1).sum(dim=1)
            if n_members > 1:
                disagreement += mean.var(dim=0).mean(dim=-1).sum()
        out = {k: v / x.shape[0] for k, v in sums.items()}
        out["disagreement"] = disagreement / x.shape[0]
        return out

    @torch.no_grad()
    def r2(self, x: Tensor, obs: Tensor, y_raw: Tensor, chunk: int = 10_000) -> Tensor:
        """Per-dimension R^2 of the ensemble-mean prediction of ``[delta obs, reward]``, in original units.

        ``1 - SSE_d / SST_d`` over the rows; with ``target="next_obs"`` the prediction is turned into a delta
        first, so the figure means the same for both targets. Dimensions with (near) zero variance are NaN.

        :param x: normalized inputs ``[N, in]``.
        :param obs: the rows' observations ``[N, obs_dim]`` (original units).
        :param y_raw: targets in original units (:meth:`ProbabilisticEnsemble.targets`).
        :param chunk: rows per forward pass.
        :return: ``[obs_dim + 1]``.
        """
        ens = self.ensemble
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

    # ------------------------------------------------------------------ training round
    def fit(
        self,
        obs: ArrayOrTensor,
        actions: ArrayOrTensor,
        next_obs: ArrayOrTensor,
        rewards: ArrayOrTensor,
        max_epochs: int | None = None,
        max_steps: int | None = None,
        progress: bool | None = None,
    ) -> dict[str, float]:
        """One training round on transitions (the model learns ``next_obs - obs`` and the reward).

        :param obs: observations ``[N, obs_dim]``.
        :param actions: actions ``[N, act_dim]``.
        :param next_obs: next observations ``[N, obs_dim]``.
        :param rewards: rewards ``[N]`` or ``[N, 1]``.
        :param max_epochs: overrides the constructor's ``max_epochs`` for this round.
        :param max_steps: overrides the constructor's ``max_steps`` for this round.
        :param progress: overrides the constructor's ``progress``.
        :return: floats for logging (keys without prefix): ``train_loss``, ``train_nll``, ``regularizer``,
            ``grad_norm`` (last-epoch means per member), ``holdout_mse``, ``holdout_nll``, ``holdout_logvar``,
            ``disagreement`` (after restoring the best weights; in the standardized units the model fits when
            ``target_normalization`` is on), ``holdout_r2`` (mean over output dims of :meth:`r2` on the
            holdout rows; per dimension in :attr:`last_r2`), ``epochs``, ``train_steps``, ``n_train``,
            ``n_holdout``, ``fit_time_s``.
        """
        t0 = time.perf_counter()
        obs_t, act_t, next_t, rew_t = self._check_inputs(obs, actions, next_obs, rewards)
        max_epochs = self.max_epochs if max_epochs is None else max_epochs
        max_steps = self.max_steps if max_steps is None else max_steps
        progress = self.progress if progress is None else progress
        ens = self.ensemble
        device = ens.device
        gen = self.generator
        n_members = ens.ensemble_size

        ens.fit_normalizer(obs_t, act_t)
        x_all = ens.normalize_inputs(obs_t, act_t)
        y_raw = ens.targets(obs_t, next_t, rew_t)
        ens.fit_output_normalizer(y_raw if self.target_normalization else None)
        y_all = ens.normalize_targets(y_raw)
        n = x_all.shape[0]
        n_holdout = min(self.max_holdout, int(n * self.holdout_ratio))
        if self.holdout_ratio > 0 and self.max_holdout > 0:
            n_holdout = max(n_holdout, 1)
        if n_holdout == 0 and max_epochs is None and max_steps is None:
            raise ValueError("without a holdout set (holdout_ratio=0) set max_epochs or max_steps")
        perm = torch.randperm(n, device=device, generator=gen)
        hold_idx, train_idx = perm[:n_holdout], perm[n_holdout:]
        x_train, y_train = x_all[train_idx], y_all[train_idx]
        x_hold, y_hold = x_all[hold_idx], y_all[hold_idx]
        n_train = x_train.shape[0]

        boot_draws = torch.randint(n_train, (n_members, n_train), device=device, generator=gen)
        if self.bootstrap == "weights":
            weights = torch.zeros(n_members, n_train, device=device)
            weights.scatter_add_(1, boot_draws, torch.ones_like(weights))
        else:
            weights = torch.ones(n_members, n_train, device=device)

        params = ens.ordered_parameters()
        best_params = [p.detach().clone() for p in params]
        if n_holdout > 0:
            if self.reset_best_per_round:
                best_score = torch.full((n_members,), math.inf, device=device)
            else:
                best_score = self.evaluate(x_hold, y_hold)[self.holdout_metric]
            # Reference for "significant": the score at the last significant improvement (not the running best).
            ref_score = best_score.clone()
        epochs_since_update = 0
        epoch = 0
        steps = 0
        steps_per_epoch = math.ceil(n_train / self.batch_size)
        epoch_stats: dict[str, Tensor] = {}

        bar = None
        if progress:
            from rich.progress import Progress

            bar = Progress(transient=True)
            bar.start()
            task_id = bar.add_task(f"model ({self.loss})", total=max_epochs)
        try:
            while max_epochs is None or epoch < max_epochs:
                if max_steps is not None and steps >= max_steps:
                    break
                epoch_stats = {}
                if self.bootstrap == "resample":
                    order = torch.argsort(torch.rand(n_members, n_train, device=device, generator=gen), dim=1)
                else:
                    order = torch.randperm(n_train, device=device, generator=gen)
                n_batches = 0
                for b in range(steps_per_epoch):
                    if max_steps is not None and steps >= max_steps:
                        break
                    sl = slice(b * self.batch_size, (b + 1) * self.batch_size)
                    if self.bootstrap == "resample":
                        rows = boot_draws.gather(1, order[:, sl])  # [B, n]
                        x, y, w = x_train[rows], y_train[rows], weights[:, : rows.shape[1]]
                    else:
                        rows = order[sl]
                        x, y, w = x_train[rows], y_train[rows], weights[:, rows]
                    stats = self._step(x, y, w)
                    for k, v in stats.items():
                        epoch_stats[k] = epoch_stats.get(k, 0.0) + v
                    n_batches += 1
                    steps += 1
                epoch_stats = {k: v / max(n_batches, 1) for k, v in epoch_stats.items()}
                epoch += 1
                if bar is not None:
                    bar.update(task_id, advance=1, description=f"model ({self.loss}) epoch {epoch}")
                if n_holdout > 0:
                    score = self.evaluate(x_hold, y_hold)[self.holdout_metric]
                    # Any gain is kept (checkpoint); only a gain above the relative threshold resets the
                    # patience counter. Requiring the threshold for the checkpoint too would restore the
                    # round's starting weights whenever a round gains < 1%, and a model refitted every 250
                    # env steps with few gradient steps per round would then never accumulate learning.
                    better = score < best_score
                    gain = (ref_score - score) / ref_score.abs().clamp_min(1e-12)
                    significant = torch.isinf(ref_score) | (gain > self.improvement_threshold)
                    if bool(better.any()):
                        mask = better.view(-1, 1, 1)
                        best_params = [
                            torch.where(mask, p.detach(), bp)
                            for p, bp in zip(params, best_params, strict=True)
                        ]
                        best_score = torch.where(better, score, best_score)
                    if bool(significant.any()):
                        ref_score = torch.where(significant, score, ref_score)
                        epochs_since_update = 0
                    else:
                        epochs_since_update += 1
                    if epochs_since_update >= self.patience:
                        break
        finally:
            if bar is not None:
                bar.stop()

        if n_holdout > 0:
            with torch.no_grad():
                for p, bp in zip(params, best_params, strict=True):
                    p.copy_(bp)
        if self.target_update == "round":
            ens.update_target(self.target_rho)
        self.num_rounds += 1

        eval_idx = hold_idx if n_holdout > 0 else train_idx
        x_eval, y_eval = (x_hold, y_hold) if n_holdout > 0 else (x_train, y_train)
        final = self.evaluate(x_eval, y_eval)
        self.last_r2 = self.r2(x_eval, obs_t[eval_idx], y_raw[eval_idx])
        if self.num_elites is not None and self.num_elites < n_members:
            ens.set_elites(torch.argsort(final[self.holdout_metric])[: self.num_elites])

        def member_mean(key: str) -> float:
            value = epoch_stats.get(key)
            return float(value.mean()) if isinstance(value, Tensor) else float("nan")

        return {
            "train_loss": member_mean("loss"),
            "train_nll": member_mean("nll"),
            "regularizer": member_mean("regularizer"),
            "grad_norm": float(epoch_stats["grad_norm"]) if "grad_norm" in epoch_stats else float("nan"),
            "holdout_mse": float(final["mse"].mean()),
            "holdout_nll": float(final["nll"].mean()),
            "holdout_logvar": float(final["logvar"].mean()),
            "disagreement": float(final["disagreement"]),
            "holdout_r2": float(torch.nanmean(self.last_r2)),
            "epochs": float(epoch),
            "train_steps": float(steps),
            "n_train": float(n_train),
            "n_holdout": float(n_holdout),
            "fit_time_s": time.perf_counter() - t0,
        }

    def fit_buffer(self, buffer: ReplayBuffer, **fit_kwargs: Any) -> dict[str, float]:
        """One training round on the contents of an SB3 :class:`~stable_baselines3.common.buffers.ReplayBuffer`.

        Uses the stored ``next_observations`` (SB3 already stores the true final observation of truncated
        episodes there). Buffers with ``optimize_memory_usage=True`` are rejected, since their next
        observation at an episode boundary is the next episode's first one.

        :param buffer: replay buffer with flat observation and action spaces.
        :param fit_kwargs: forwarded to :meth:`fit` (``max_epochs``, ``max_steps``, ``progress``).
        :return: see :meth:`fit`.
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

        return self.fit(
            rows(buffer.observations),
            rows(buffer.actions),
            rows(buffer.next_observations),
            rows(buffer.rewards).reshape(-1),
            **fit_kwargs,
        )

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Trainer state: the ensemble's state dict, the optimizer, the random generator and counters.

        :return: a picklable dict (``torch.save``-able).
        """
        return {
            "ensemble": self.ensemble.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "num_updates": self.num_updates,
            "num_rounds": self.num_rounds,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`.

        :param state: as returned by :meth:`state_dict`.
        """
        missing = {"ensemble", "optimizer", "generator", "num_updates", "num_rounds"} - set(state)
        if missing:
            raise KeyError(f"trainer state is missing {sorted(missing)}")
        self.ensemble.load_state_dict(state["ensemble"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(
            state["generator"].cpu() if hasattr(state["generator"], "cpu") else state["generator"]
        )
        self.num_updates = int(state["num_updates"])
        self.num_rounds = int(state["num_rounds"])
