"""The epoch loop of one :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer` round, and the round's metrics.

:func:`run_epochs` runs mini-batch gradient steps over the round's data epoch after epoch until the epoch or
step cap is reached or :class:`~sb3_uduc.dynamics.holdout.EarlyStopping` runs out of patience;
:func:`round_metrics` turns the last epoch's statistics and the final holdout scores into the floats
:meth:`~sb3_uduc.dynamics.trainer.EnsembleTrainer.fit` returns.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch
from torch import Tensor

from sb3_uduc.dynamics.holdout import EarlyStopping
from sb3_uduc.dynamics.training_data import RoundData, epoch_batches

#: ``(x, y, w) -> per-member statistics``: one gradient step on a mini-batch.
StepFn = Callable[[Tensor, Tensor, Tensor], dict[str, Tensor]]


def run_epochs(
    data: RoundData,
    step: StepFn,
    stopper: EarlyStopping | None,
    holdout_score: Callable[[], Tensor],
    *,
    bootstrap: str,
    batch_size: int,
    generator: torch.Generator,
    max_epochs: int | None,
    max_steps: int | None,
    progress: bool,
    label: str,
) -> tuple[int, int, dict[str, Tensor]]:
    """Train epoch after epoch until a cap is reached or early stopping ends the round.

    :param data: the round's data.
    :param step: one gradient step on ``(x, y, w)``, returning per-member statistics.
    :param stopper: early stopping on the holdout score (``None``: no holdout set, run to the caps).
    :param holdout_score: ``[B]`` holdout scores of the current weights (called after every epoch).
    :param bootstrap: ``"weights"``, ``"resample"`` or ``"none"``.
    :param batch_size: rows per member per gradient step.
    :param generator: random generator of the epoch orders.
    :param max_epochs: cap on epochs (``None``: until early stopping).
    :param max_steps: cap on gradient steps (``None``: no cap).
    :param progress: show a rich progress bar over epochs.
    :param label: the progress bar's description, e.g. ``"model (uduc)"``.
    :return: ``(epochs, steps, epoch_stats)`` with the last epoch's per-batch means of the step statistics.
    """
    epoch = 0
    steps = 0
    epoch_stats: dict[str, Tensor] = {}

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
            for x, y, w in epoch_batches(data, bootstrap, batch_size, generator):
                if max_steps is not None and steps >= max_steps:
                    break
                stats = step(x, y, w)
                for k, v in stats.items():
                    epoch_stats[k] = epoch_stats.get(k, 0.0) + v
                n_batches += 1
                steps += 1
            epoch_stats = {k: v / max(n_batches, 1) for k, v in epoch_stats.items()}
            epoch += 1
            if bar is not None:
                bar.update(task_id, advance=1, description=f"{label} epoch {epoch}")
            if stopper is not None and stopper.update(holdout_score()):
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
