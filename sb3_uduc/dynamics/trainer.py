"""Trainer for :class:`~sb3_uduc.dynamics.ensemble.ProbabilisticEnsemble`: bootstrap, holdout, early stopping.

The loss is a loss object of :mod:`~sb3_uduc.dynamics.losses` (``UDUC(coef=1e-3, tau=1.0)``), or its name
(:data:`~sb3_uduc.dynamics.losses.LOSS_NAMES`) with the flat options of before (``reg_coef``, ``uduc_tau``,
``nll_reduction``, ...), which :func:`~sb3_uduc.dynamics.objective.build_loss` converts:

- ``"nll"`` (:class:`~sb3_uduc.dynamics.losses.NLL`): plain MBPO, the Gaussian NLL of Eq. 1 only;
- ``"l2"`` (:class:`~sb3_uduc.dynamics.losses.L2`): NLL + ``reg_coef * ||theta_b||`` (the Euclidean norm of
  member ``b``'s MLP weights and biases);
- ``"fdiv"`` (:class:`~sb3_uduc.dynamics.losses.FDIV`): NLL + ``reg_coef * fdiv_regularizer`` on mean
  predictions at inputs drawn from a widened Gaussian (``fdiv_noise_scale`` times the data's std, around the
  data's mean);
- ``"uduc"`` (:class:`~sb3_uduc.dynamics.losses.UDUC`): Eq. 3 with one sample from every member's target
  network per row.

Every member's total loss also carries the log-variance bound penalty; members' losses are summed, so each
member's gradient is independent of the ensemble size. The parts of a round live beside this module: the
loss's construction and the mini-batch loss in :mod:`~sb3_uduc.dynamics.objective`, the data handling in
:mod:`~sb3_uduc.dynamics.training_data`, holdout scores and early stopping in :mod:`~sb3_uduc.dynamics.holdout`,
the gradient step, the epoch loop and the round's metrics in :mod:`~sb3_uduc.dynamics.epoch_loop` (typed against
its :class:`~sb3_uduc.dynamics.epoch_loop.TrainableEnsemble`, and shared with the cart-pole study's physics
trainer). The trainer takes a plain
coefficient: Table 5's per-task values (:mod:`sb3_uduc.envs.specs.reg_coef`) are looked up by the model-based
learner for its env.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from functools import partial
from typing import Any

import torch
from stable_baselines3.common.buffers import ReplayBuffer
from torch import Tensor

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.epoch_loop import NonFiniteLossError, checked_gradient_step, round_metrics, run_epochs
from sb3_uduc.dynamics.holdout import EarlyStopping, holdout_r2, holdout_scores
from sb3_uduc.dynamics.losses import Loss
from sb3_uduc.dynamics.normalization import ArrayOrTensor
from sb3_uduc.dynamics.objective import build_loss, minibatch_loss
from sb3_uduc.dynamics.training_data import (
    RoundData,
    buffer_transitions,
    checked_transitions,
    epoch_batches,
    prepare_round,
)

__all__ = [
    "BOOTSTRAP_MODES",
    "HOLDOUT_METRICS",
    "TARGET_UPDATE_MODES",
    "EnsembleTrainer",
    "NonFiniteLossError",
]

BOOTSTRAP_MODES: tuple[str, ...] = ("weights", "resample", "none")
TARGET_UPDATE_MODES: tuple[str, ...] = ("step", "round")
HOLDOUT_METRICS: tuple[str, ...] = ("mse", "nll")


def _make_adam(params: list[torch.nn.Parameter], lr: float, weight_decay: float) -> torch.optim.Adam:
    """Adam with the fused kernel where this torch build has it (CPU and CUDA; a faster step than the for-loop
    Adam: BENCHMARKS.md, "Dynamics ensemble")."""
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
    :param loss: a loss object (:class:`~sb3_uduc.dynamics.losses.UDUC`, ...; then the flat loss options
        below stay ``None``) or a name, ``"nll"``, ``"l2"``, ``"fdiv"`` or ``"uduc"``, with the
        flat options (see :func:`~sb3_uduc.dynamics.objective.build_loss`).
    :param reg_coef: regularization coefficient ``lambda`` (must be ``None`` or 0 for ``"nll"``), or a mapping
        ``{loss: coef}``; ``None``: the loss's default, :data:`~sb3_uduc.dynamics.losses.FALLBACK_REG_COEF`
        (a task's Table 5 value: :func:`sb3_uduc.envs.default_reg_coef`).
    :param uduc_tau: UDUC temperature ``tau`` (``None``: 1).
    :param self_regularization: include each member's own target sample in its UDUC contrast set (``None``:
        yes).
    :param target_rho: Polyak rate ``rho`` of the target update ``theta_bar <- rho theta + (1 - rho) theta_bar``.
    :param target_update: ``"step"`` (after every gradient step, MoCo style; default) or ``"round"`` (once per
        :meth:`fit`, Algorithm 1 line 9).
    :param nll_reduction: reduction of the NLL over output dims, ``"mean"`` (``None``: the default) or
        ``"sum"`` (Eq. 1 literally). It sets the scale of ``L_PE`` and so UDUC's effective temperature; the
        holdout NLL uses it too.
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
    :param fdiv_noise_scale: FDIV inputs are drawn from ``N(data mean, (scale * data std)^2)`` (``None``: 5).
    :param fdiv_squash: map applied to the (standardized) means before the FDIV distance: ``"tanh"`` (bounded;
        ``None``: this default) or ``"none"`` (the raw means; unbounded below, it diverges on walker_stand; see
        :func:`~sb3_uduc.dynamics.losses.fdiv_regularizer`).
    :param holdout_metric: early-stopping score, ``"mse"`` of the mean or ``"nll"``.
    :param max_grad_norm: clip the global gradient norm (``None``: no clipping, the norm is still logged).
    :param target_normalization: standardize the regression targets per output dimension (mean and std of the
        round's data, undone in :meth:`ProbabilisticEnsemble.predict`); without it the raw targets are fitted
        (the walker's velocity deltas have std 6-10, which leaves a freshly initialised model on a plateau for
        hundreds of steps).
    :param reset_best_per_round: start every round's best score empty (MBPO); ``False`` scores the round's
        starting weights first and restores them when no epoch beats them.
    :param seed: seed of the trainer's random generator (bootstrap, batches, samples).
    :param progress: show a rich progress bar over epochs.
    """

    def __init__(
        self,
        ensemble: ProbabilisticEnsemble,
        loss: str | Loss = "uduc",
        reg_coef: float | Mapping[str, float] | None = None,
        uduc_tau: float | None = None,
        self_regularization: bool | None = None,
        target_rho: float = 0.01,
        target_update: str = "step",
        nll_reduction: str | None = None,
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
        fdiv_noise_scale: float | None = None,
        fdiv_squash: str | None = None,
        holdout_metric: str = "mse",
        max_grad_norm: float | None = None,
        target_normalization: bool = True,
        reset_best_per_round: bool = True,
        seed: int | None = None,
        progress: bool = False,
    ) -> None:
        if not isinstance(ensemble, ProbabilisticEnsemble):
            raise TypeError(f"ensemble must be a ProbabilisticEnsemble, got {type(ensemble).__name__}")
        loss_object = build_loss(
            loss,
            reg_coef=reg_coef,
            uduc_tau=uduc_tau,
            self_regularization=self_regularization,
            nll_reduction=nll_reduction,
            fdiv_noise_scale=fdiv_noise_scale,
            fdiv_squash=fdiv_squash,
        )
        _check_choice("target_update", target_update, TARGET_UPDATE_MODES)
        _check_choice("bootstrap", bootstrap, BOOTSTRAP_MODES)
        _check_choice("holdout_metric", holdout_metric, HOLDOUT_METRICS)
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
        #: the loss object (its name: :attr:`loss_name`; its settings: ``trainer.loss.coef``, ...)
        self.loss: Loss = loss_object
        self.target_rho = float(target_rho)
        self.target_update = target_update
        self.batch_size = int(batch_size)
        self.holdout_ratio = float(holdout_ratio)
        self.max_holdout = int(max_holdout)
        self.patience = int(patience)
        self.improvement_threshold = float(improvement_threshold)
        self.max_epochs = max_epochs
        self.max_steps = max_steps
        self.num_elites = num_elites
        self.bootstrap = bootstrap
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

    # ------------------------------------------------------------------ the loss's settings
    @property
    def loss_name(self) -> str:
        """The loss's name (``"uduc"``, ...), as in :data:`~sb3_uduc.dynamics.losses.LOSS_NAMES`."""
        return self.loss.name

    @property
    def reg_coef(self) -> float:
        """The loss's regularization coefficient ``lambda`` (``trainer.loss.coef``; 0 for ``"nll"``)."""
        return self.loss.coef

    @property
    def nll_reduction(self) -> str:
        """The NLL's reduction over output dims (``trainer.loss.reduction``), also the holdout NLL's."""
        return self.loss.reduction

    # ------------------------------------------------------------------ one gradient step
    def _loss(self, x: Tensor, y: Tensor, w: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """Total loss (summed over members) for inputs ``x`` ([N, in] shared or [B, N, in]), targets and weights."""
        return minibatch_loss(self.ensemble, x, y, w, loss=self.loss, generator=self.generator)

    def _step(self, batch: tuple[Tensor, Tensor, Tensor]) -> dict[str, Tensor]:
        """One gradient step on a mini-batch ``(x, y, w)``; the Polyak update follows with ``target_update="step"``."""
        total, stats = self._loss(*batch)
        grad_norm = checked_gradient_step(
            self.ensemble,
            self.optimizer,
            total,
            target_rho=self.target_rho if self.target_update == "step" else None,
            max_grad_norm=self.max_grad_norm,
            step_index=self.num_updates,
            loss_name=self.loss.name,
        )
        self.num_updates += 1
        stats["grad_norm"] = grad_norm.detach()
        return stats

    def _stop_early(self, stopper: EarlyStopping, data: RoundData) -> bool:
        """After an epoch: update early stopping with the holdout score; ``True`` ends the round."""
        return stopper.update(self.evaluate(data.x_hold, data.y_hold)[self.holdout_metric])

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, x: Tensor, y: Tensor, chunk: int = 10_000) -> dict[str, Tensor]:
        """Per-member holdout scores on normalized inputs ``x [N, in]`` and targets ``y [N, D]``.

        :param x: normalized inputs.
        :param y: targets ``[delta obs, reward]``.
        :param chunk: rows per forward pass.
        :return: dict of ``[B]`` tensors ``mse``, ``nll``, ``logvar`` and a scalar ``disagreement`` (variance
            of the members' means across members, averaged over rows and output dims).
        """
        return holdout_scores(self.ensemble, x, y, self.nll_reduction, chunk)

    def r2(self, x: Tensor, obs: Tensor, y_raw: Tensor, chunk: int = 10_000) -> Tensor:
        """Per-dimension R^2 of the ensemble-mean prediction of ``[delta obs, reward]``, in original units.

        See :func:`~sb3_uduc.dynamics.holdout.holdout_r2`.

        :param x: normalized inputs ``[N, in]``.
        :param obs: the rows' observations ``[N, obs_dim]`` (original units).
        :param y_raw: targets in original units (:meth:`ProbabilisticEnsemble.targets`).
        :param chunk: rows per forward pass.
        :return: ``[obs_dim + 1]``.
        """
        return holdout_r2(self.ensemble, x, obs, y_raw, chunk)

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
        transitions = checked_transitions(self.ensemble, obs, actions, next_obs, rewards)
        max_epochs = self.max_epochs if max_epochs is None else max_epochs
        max_steps = self.max_steps if max_steps is None else max_steps
        progress = self.progress if progress is None else progress
        ens = self.ensemble
        n_members = ens.ensemble_size
        data = prepare_round(
            ens,
            transitions,
            target_normalization=self.target_normalization,
            holdout_ratio=self.holdout_ratio,
            max_holdout=self.max_holdout,
            bootstrap=self.bootstrap,
            generator=self.generator,
            limited=max_epochs is not None or max_steps is not None,
        )
        n_holdout = data.n_holdout
        stopper = None
        after_epoch: Callable[[], bool] | None = None
        if n_holdout > 0:
            if self.reset_best_per_round:
                best_score = torch.full((n_members,), math.inf, device=ens.device)
            else:
                best_score = self.evaluate(data.x_hold, data.y_hold)[self.holdout_metric]
            stopper = EarlyStopping(
                ens.ordered_parameters(), best_score, self.improvement_threshold, self.patience
            )
            after_epoch = partial(self._stop_early, stopper, data)
        epochs, steps, epoch_stats = run_epochs(
            lambda: epoch_batches(data, self.bootstrap, self.batch_size, self.generator),
            self._step,
            after_epoch=after_epoch,
            max_epochs=max_epochs,
            max_steps=max_steps,
            progress=progress,
            label=f"model ({self.loss.name})",
        )
        if stopper is not None:
            stopper.restore()
        if self.target_update == "round":
            ens.update_target(self.target_rho)
        self.num_rounds += 1

        eval_idx = data.hold_idx if n_holdout > 0 else data.train_idx
        x_eval, y_eval = (data.x_hold, data.y_hold) if n_holdout > 0 else (data.x_train, data.y_train)
        final = self.evaluate(x_eval, y_eval)
        self.last_r2 = self.r2(x_eval, data.obs[eval_idx], data.y_raw[eval_idx])
        if self.num_elites is not None and self.num_elites < n_members:
            ens.set_elites(torch.argsort(final[self.holdout_metric])[: self.num_elites])
        return round_metrics(epoch_stats, final, self.last_r2, epochs, steps, data.n_train, n_holdout, t0)

    def fit_buffer(self, buffer: ReplayBuffer, **fit_kwargs: Any) -> dict[str, float]:
        """One training round on the contents of an SB3 :class:`~stable_baselines3.common.buffers.ReplayBuffer`.

        Uses the stored ``next_observations`` (SB3 already stores the true final observation of truncated
        episodes there). Buffers with ``optimize_memory_usage=True`` are rejected, since their next
        observation at an episode boundary is the next episode's first one.

        :param buffer: replay buffer with flat observation and action spaces.
        :param fit_kwargs: forwarded to :meth:`fit` (``max_epochs``, ``max_steps``, ``progress``).
        :return: see :meth:`fit`.
        """
        return self.fit(*buffer_transitions(buffer), **fit_kwargs)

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
