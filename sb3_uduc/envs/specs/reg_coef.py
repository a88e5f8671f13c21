"""Regularization coefficients of the paper's Table 5 (``lambda`` of the L2, FDIV and UDUC losses) per task.

A task property like Table 1's test ranges (:mod:`sb3_uduc.envs.specs.tasks`): the model-based learners look
it up for their env when ``reg_coef`` is ``None`` and give the dynamics trainer the number; the trainer and the
losses know no task (a loss class's own default coefficient is
:data:`~sb3_uduc.dynamics.losses.FALLBACK_REG_COEF`).
"""

from __future__ import annotations

__all__ = ["DEFAULT_REG_COEF", "default_reg_coef"]

#: Regularization coefficients of Table 5 (``DEFAULT_REG_COEF[task][loss]``); "nll" (plain MBPO) has none.
DEFAULT_REG_COEF: dict[str, dict[str, float]] = {
    "WalkerStand": {"nll": 0.0, "l2": 1e-1, "fdiv": 1e-2, "uduc": 1e-2},
    "WalkerWalk": {"nll": 0.0, "l2": 1e-2, "fdiv": 1e-3, "uduc": 1e-3},
    "HumanoidWalk": {"nll": 0.0, "l2": 1e-2, "fdiv": 1e-4, "uduc": 1e-3},
}
#: The losses of Table 5, in the order of :data:`~sb3_uduc.dynamics.losses.LOSS_NAMES` (a test checks it).
TABLE5_LOSSES: tuple[str, ...] = ("nll", "l2", "fdiv", "uduc")


def _task_key(task: str) -> str:
    """``"UDUC/WalkerStand-thigh0.4-v0"``, ``"walker_stand"``, ``"WalkerStand"`` -> ``"walkerstand"``."""
    base = task.split("/")[-1].split("-")[0]
    return "".join(ch for ch in base.lower() if ch.isalnum())


def default_reg_coef(task: str, loss: str) -> float:
    """Table 5's regularization coefficient for a task and loss.

    :param task: task name (``"WalkerStand"``, ``"walker_stand"`` or a UDUC env ID).
    :param loss: one of :data:`TABLE5_LOSSES` (the names of :data:`~sb3_uduc.dynamics.losses.LOSS_NAMES`).
    :return: the coefficient (0 for ``"nll"``).
    :raises KeyError: for another loss, or a task without a row
    """
    if loss not in TABLE5_LOSSES:
        raise KeyError(f"Unknown loss {loss!r}; valid choices: {', '.join(TABLE5_LOSSES)}")
    by_key = {_task_key(name): row for name, row in DEFAULT_REG_COEF.items()}
    key = _task_key(task)
    if key not in by_key:
        raise KeyError(
            f"No Table-5 coefficient for task {task!r}; valid tasks: {', '.join(DEFAULT_REG_COEF)}"
        )
    if loss not in by_key[key]:
        raise KeyError(f"Table 5 has no coefficient for loss {loss!r}; it has: {', '.join(by_key[key])}")
    return by_key[key][loss]
