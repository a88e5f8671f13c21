"""Regularization coefficients of the paper's Table 5 (``lambda`` of the L2, FDIV and UDUC losses) per task."""

from __future__ import annotations

from sb3_uduc.dynamics.losses import LOSS_NAMES, LOSSES

#: Regularization coefficients of Table 5 (``DEFAULT_REG_COEF[task][loss]``); "nll" (plain MBPO) has none.
DEFAULT_REG_COEF: dict[str, dict[str, float]] = {
    "WalkerStand": {"nll": 0.0, "l2": 1e-1, "fdiv": 1e-2, "uduc": 1e-2},
    "WalkerWalk": {"nll": 0.0, "l2": 1e-2, "fdiv": 1e-3, "uduc": 1e-3},
    "HumanoidWalk": {"nll": 0.0, "l2": 1e-2, "fdiv": 1e-4, "uduc": 1e-3},
}
#: Used when neither ``reg_coef`` nor ``task`` is given: each loss class's default coefficient, the per-loss
#: median over Table 5's three tasks (which is the walker_walk row): nll 0, l2 1e-2, fdiv 1e-3, uduc 1e-3.
FALLBACK_REG_COEF: dict[str, float] = {name: cls().coef for name, cls in LOSSES.items()}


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
    if loss not in by_key[key]:
        raise KeyError(f"Table 5 has no coefficient for loss {loss!r}; it has: {', '.join(by_key[key])}")
    return by_key[key][loss]
