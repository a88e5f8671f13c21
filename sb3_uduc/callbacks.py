"""The rollout callback of MBPO-style learners: it only triggers; the algorithm owns the schedule, model and buffers.

Every ``model_train_freq`` env steps (counted from ``learning_starts``, so with the paper's settings at
steps 5000, 5250, ...: Algorithm 1's ``i mod F_model == 0``) the algorithm (1) trains the ensemble on the REAL
replay buffer (the trainer also moves the target networks), and (2) rolls the current policy out in the model
and writes the synthetic transitions to the separate model buffer. :class:`ModelRolloutCallback` is what runs
it, after every env step: SB3 calls callbacks right after ``env.step()``, before it stores the step's
transition and before its ``_on_step()`` hook, and before the user's callbacks (it is the first of them), so the
fit at step ``k`` sees the ``k - 1`` transitions before it and a user's callback at step ``k`` sees the update of
step ``k`` (docs/ARCHITECTURE.md, "The env step", says why it is not ``_on_step()``). Any SB3 off-policy
algorithm that implements :class:`SupportsModelRollouts` can use it; the model-based learners
(:class:`~sb3_uduc.model_based.ModelBasedMixin`: ``SACWithModel``, ``TD3WithModel``, ``TQCWithModel``,
``CrossQWithModel``) add it to ``learn()`` automatically.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["ModelRolloutCallback", "SupportsModelRollouts", "rollout_length"]


@runtime_checkable
class SupportsModelRollouts(Protocol):
    """What the callback needs from the algorithm: its schedule (:meth:`sync_model_schedule`,
    :meth:`model_update_due`) and the update itself (:meth:`update_model`)."""

    def sync_model_schedule(self) -> None:
        """At the start of ``learn()``: restart the schedule if the step counter was reset."""
        ...

    def model_update_due(self) -> bool:
        """Whether a model update is due at the current env step."""
        ...

    def update_model(self) -> tuple[dict[str, float], dict[str, float]]:
        """Fit the dynamics model on the real replay buffer, then fill the model buffer: ``(fit, rollouts)``."""
        ...


def rollout_length(epoch: float, schedule: tuple[float, float, float, float] | list[float]) -> int:
    """MBPO's rollout-length schedule ``[epoch_a, epoch_b, len_a, len_b]``: linear in the epoch, clipped.

    ``len_a`` up to ``epoch_a``, ``len_b`` from ``epoch_b`` on, linear in between, truncated to an int
    (Table 4: ``[20, 150, 1, 1]`` = always 1; humanoid ``[20, 300, 1, 25]``).

    :param epoch: current epoch (env steps // epoch_length)
    :param schedule: ``[epoch_a, epoch_b, len_a, len_b]``
    :return: rollout length (>= 1)
    """
    if len(schedule) != 4:
        raise ValueError(f"rollout_schedule must be [epoch_a, epoch_b, len_a, len_b], got {schedule!r}")
    epoch_a, epoch_b, len_a, len_b = (float(v) for v in schedule)
    if epoch_b < epoch_a or min(len_a, len_b) < 1:
        raise ValueError(f"rollout_schedule needs epoch_a <= epoch_b and lengths >= 1, got {schedule!r}")
    if epoch <= epoch_a or epoch_b == epoch_a:
        length = len_a if epoch <= epoch_a else len_b
    elif epoch >= epoch_b:
        length = len_b
    else:
        length = len_a + (epoch - epoch_a) / (epoch_b - epoch_a) * (len_b - len_a)
    return max(1, int(length))


#: Minimum number of real transitions before the first model update (the trainer needs a holdout split).
MIN_REAL_TRANSITIONS = 10


class ModelRolloutCallback(BaseCallback):
    """Runs the model updates of an MBPO-style algorithm when they are due (see the module docstring).

    The schedule state lives in the algorithm (:meth:`SupportsModelRollouts.model_update_due`), so it survives
    ``save``/``load`` and several ``learn()`` calls; the callback holds none. It logs nothing itself: the
    algorithm's work methods record ``model/*`` keys.

    :param verbose: 1 prints one line per model update
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose=verbose)
        #: number of model updates triggered by this callback
        self.n_model_updates = 0

    def _algorithm(self) -> SupportsModelRollouts:
        algo = self.model
        assert isinstance(algo, SupportsModelRollouts)
        return algo

    # _init_callback, _on_training_start, _on_step: BaseCallback's hooks for subclasses (its public methods call them)
    def _init_callback(self) -> None:
        if not isinstance(self.model, SupportsModelRollouts):
            raise TypeError(
                f"ModelRolloutCallback needs an algorithm with model_update_due() and update_model() around "
                f"train_model() and rollout_model() (e.g. SACWithModel), got {type(self.model).__name__}"
            )

    def _on_training_start(self) -> None:
        self._algorithm().sync_model_schedule()

    def due(self) -> bool:
        """Whether a model update is due now (the algorithm's :meth:`~SupportsModelRollouts.model_update_due`).

        :return: ``True`` when the algorithm's schedule says so
        """
        return self._algorithm().model_update_due()

    def _on_step(self) -> bool:
        algo = self._algorithm()
        if not algo.model_update_due():
            return True
        fit, roll = algo.update_model()
        self.n_model_updates += 1
        if self.verbose >= 1:
            print(
                f"[model] step {self.model.num_timesteps}: holdout_r2={fit.get('holdout_r2', float('nan')):.3f} "
                f"holdout_mse={fit.get('holdout_mse', float('nan')):.4g} epochs={fit.get('epochs', 0):.0f} "
                f"steps={fit.get('train_steps', 0):.0f} ({fit.get('fit_time_s', 0):.1f} s) "
                f"rollout_length={roll.get('rollout_length', 0):.0f} "
                f"synthetic={roll.get('synthetic_size', 0):.0f}"
                + "".join(
                    f" {key}={roll[key]:.0f}"
                    for key in ("nonfinite", "rollout_out_of_range")
                    if roll.get(key, 0) > 0
                )
            )
        return True
