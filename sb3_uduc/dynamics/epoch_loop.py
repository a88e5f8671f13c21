"""The training loop both ensemble trainers share: the gradient step, the epoch loop, and a round's metrics.

The loop is typed against :class:`TrainableEnsemble`, the few things of a model it touches (its parameters in
a fixed order and the Polyak update of its target copies), so the neural ensemble's
:class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer` and the cart-pole study's physics-parameter trainer
(:class:`~sb3_uduc.control.physics_trainer.PhysicsEnsembleTrainer`) run the same code:

- :func:`gradient_step` (the physics trainer's) and :func:`checked_gradient_step` (the neural trainer's: it
  refuses a non-finite loss or gradient and clips the gradient norm): one optimizer step on a loss, then the
  Polyak update of the targets;
- :func:`run_epochs`: mini-batch steps epoch after epoch until the epoch or step cap is reached or an
  after-epoch check (the neural trainer's :class:`~sb3_uduc.dynamics.holdout.EarlyStopping`) ends the round;
- :func:`round_metrics`: the floats :meth:`~sb3_uduc.dynamics.trainer.EnsembleTrainer.fit` returns.

What differs between the trainers stays with them: the data (batches), the loss of a batch and the metrics.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Protocol, TypeVar, runtime_checkable

import torch
from torch import Tensor, nn

__all__ = [
    "NonFiniteLossError",
    "TrainableEnsemble",
    "checked_gradient_step",
    "gradient_step",
    "round_metrics",
    "run_epochs",
]

BatchT = TypeVar("BatchT")
#: a step statistic: a ``[B]`` tensor (the neural trainer) or a float (the physics trainer)
StatT = TypeVar("StatT", Tensor, float)


class NonFiniteLossError(ValueError):
    """A training step produced a non-finite loss or gradient; the step was refused (weights unchanged)."""


@runtime_checkable
class TrainableEnsemble(Protocol):
    """What the shared training loop needs of an ensemble with Polyak-averaged target copies.

    :class:`~sb3_uduc.dynamics.ensemble.ProbabilisticEnsemble` and the cart-pole study's
    :class:`~sb3_uduc.control.physics_ensemble.CartpolePhysicsEnsemble` implement it.
    """

    @property
    def ensemble_size(self) -> int:
        """The number of members ``B``."""
        ...

    def ordered_parameters(self) -> list[nn.Parameter]:
        """The trained parameters in a fixed order (the optimizer's and the gradient norm's)."""
        ...

    def update_target(self, rho: float) -> None:
        """Polyak update of the target copies: ``target <- (1 - rho) target + rho online``."""
        ...


def gradient_step(
    model: TrainableEnsemble, optimizer: torch.optim.Optimizer, total: Tensor, *, target_rho: float | None
) -> None:
    """One plain optimizer step on the scalar ``total``, then the Polyak update of the targets.

    The physics trainer's step: no check and no gradient norm (its log-parameters' gradients can be large
    enough that their float32 norm overflows while Adam's normalized step stays finite).

    :param model: the ensemble whose parameters ``optimizer`` holds.
    :param optimizer: the optimizer of ``model.ordered_parameters()``.
    :param total: the loss to minimize (summed over members).
    :param target_rho: Polyak rate of the target update after the step (``None``: no update).
    """
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    _step_and_update_target(model, optimizer, target_rho)


def checked_gradient_step(
    model: TrainableEnsemble,
    optimizer: torch.optim.Optimizer,
    total: Tensor,
    *,
    target_rho: float | None,
    max_grad_norm: float | None = None,
    step_index: int = 0,
    loss_name: str = "model",
) -> Tensor:
    """:func:`gradient_step` that refuses a non-finite loss or gradient norm and clips the gradient norm.

    The neural trainer's step: a refused step leaves the weights and targets as they were.

    :param model: the ensemble whose parameters ``optimizer`` holds.
    :param optimizer: the optimizer of ``model.ordered_parameters()``.
    :param total: the loss to minimize (summed over members).
    :param target_rho: Polyak rate of the target update after the step (``None``: no update).
    :param max_grad_norm: clip the global gradient norm (``None``: no clipping, the norm is still computed).
    :param step_index: the step's number, for the error message.
    :param loss_name: the loss's name, for the error message.
    :return: the global gradient norm (before clipping).
    :raises NonFiniteLossError: for a non-finite loss or gradient norm.
    """
    if not bool(torch.isfinite(total)):
        raise NonFiniteLossError(
            f"non-finite {loss_name} loss ({float(total.detach())}) at gradient step {step_index}; the step was "
            "refused and the weights are unchanged. Check the data scale, lower lr, or reg_coef / uduc_tau."
        )
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    max_norm = max_grad_norm if max_grad_norm is not None else math.inf
    grad_norm = torch.nn.utils.clip_grad_norm_(model.ordered_parameters(), max_norm)
    if not bool(torch.isfinite(grad_norm)):
        optimizer.zero_grad(set_to_none=True)
        raise NonFiniteLossError(
            f"non-finite gradient norm ({float(grad_norm)}) at gradient step {step_index}; the step was "
            "refused and the weights are unchanged. Lower lr or set max_grad_norm."
        )
    _step_and_update_target(model, optimizer, target_rho)
    return grad_norm


def _step_and_update_target(
    model: TrainableEnsemble, optimizer: torch.optim.Optimizer, target_rho: float | None
) -> None:
    optimizer.step()
    if target_rho is not None:
        model.update_target(target_rho)


def run_epochs(
    epoch_batches: Callable[[], Iterable[BatchT]],
    step: Callable[[BatchT], Mapping[str, StatT]],
    *,
    after_epoch: Callable[[], bool] | None = None,
    max_epochs: int | None,
    max_steps: int | None = None,
    progress: bool = False,
    label: str = "model",
) -> tuple[int, int, dict[str, StatT]]:
    """Train epoch after epoch until a cap is reached or ``after_epoch`` ends the round.

    :param epoch_batches: one epoch's mini-batches (called at the start of every epoch; a generator draws its
        order when its first batch is requested).
    :param step: one gradient step on a batch, returning statistics (``[B]`` tensors or floats).
    :param after_epoch: called after every epoch; ``True`` ends the round (early stopping; ``None``: run to
        the caps).
    :param max_epochs: cap on epochs (``None``: until ``after_epoch`` ends the round).
    :param max_steps: cap on gradient steps (``None``: no cap).
    :param progress: show a rich progress bar over epochs.
    :param label: the progress bar's description, e.g. ``"model (uduc)"``.
    :return: ``(epochs, steps, epoch_stats)`` with the last epoch's per-batch means of the step statistics
        (summed from 0.0 in batch order, then divided by the batch count).
    """
    epoch = 0
    steps = 0
    epoch_stats: dict[str, StatT] = {}

    bar = None
    if progress:
        from rich.progress import Progress

        bar = Progress(transient=True)
        bar.start()
        task_id = bar.add_task(label, total=max_epochs)
    try:
        while max_epochs is None or epoch < max_epochs:
            if max_steps is not None and steps >= max_steps:
                break
            epoch_stats = {}
            n_batches = 0
            for batch in epoch_batches():
                if max_steps is not None and steps >= max_steps:
                    break
                stats = step(batch)
                for k, v in stats.items():
                    epoch_stats[k] = epoch_stats.get(k, 0.0) + v
                n_batches += 1
                steps += 1
            epoch_stats = {k: v / max(n_batches, 1) for k, v in epoch_stats.items()}
            epoch += 1
            if bar is not None:
                bar.update(task_id, advance=1, description=f"{label} epoch {epoch}")
            if after_epoch is not None and after_epoch():
                break
    finally:
        if bar is not None:
            bar.stop()
    return epoch, steps, epoch_stats


def round_metrics(
    epoch_stats: dict[str, Tensor],
    final: dict[str, Tensor],
    last_r2: Tensor,
    epochs: int,
    steps: int,
    n_train: int,
    n_holdout: int,
    start_time: float,
) -> dict[str, float]:
    """The floats :meth:`~sb3_uduc.dynamics.trainer.EnsembleTrainer.fit` returns for logging.

    :param epoch_stats: the last epoch's per-member step statistics (``loss``, ``nll``, ``regularizer``,
        ``grad_norm``; empty when no step ran).
    :param final: holdout scores after restoring the best weights (:func:`~sb3_uduc.dynamics.holdout.holdout_scores`).
    :param last_r2: per-dimension R^2 on the same rows.
    :param epochs: epochs run.
    :param steps: gradient steps run.
    :param n_train: training rows.
    :param n_holdout: holdout rows.
    :param start_time: ``time.perf_counter()`` at the start of the round.
    :return: see :meth:`~sb3_uduc.dynamics.trainer.EnsembleTrainer.fit`.
    """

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
        "holdout_r2": float(torch.nanmean(last_r2)),
        "epochs": float(epochs),
        "train_steps": float(steps),
        "n_train": float(n_train),
        "n_holdout": float(n_holdout),
        "fit_time_s": time.perf_counter() - start_time,
    }
