"""The rollout callback of MBPO-style learners: it only schedules; the algorithm owns model and buffers.

Every ``model_train_freq`` env steps (counted from ``learning_starts``, so with the paper's settings at
steps 5000, 5250, ...: Algorithm 1's ``i mod F_model == 0``) :class:`ModelRolloutCallback` asks the
algorithm to (1) train the ensemble on the REAL replay buffer (the trainer also moves the target networks),
and (2) roll the current policy out in the model and write the synthetic transitions to the separate model
buffer. Any SB3 off-policy algorithm that implements :class:`SupportsModelRollouts` can use it; the
model-based learners (:class:`~sb3_uduc.model_based.ModelBasedMixin`: ``SACWithModel``, ``TD3WithModel``,
``TQCWithModel``, ``CrossQWithModel``) add it to ``learn()`` automatically.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["ModelRolloutCallback", "SupportsModelRollouts", "rollout_length"]


@runtime_checkable
class SupportsModelRollouts(Protocol):
    """What the callback needs from the algorithm.

    ``model_train_freq`` (env steps between model updates), ``learning_starts``, ``num_timesteps``,
    ``replay_buffer``, the schedule state ``_last_model_step`` and the two work methods.
    """

    model_train_freq: int
    learning_starts: int
    num_timesteps: int
    _last_model_step: int

    def train_model(self) -> dict[str, float]:
        """Fit the dynamics model on the real replay buffer."""
        ...

    def rollout_model(self) -> dict[str, float]:
        """Generate synthetic transitions into the model buffer."""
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
    """Schedules model training and model rollouts of an MBPO-style algorithm (see module docstring).

    The schedule state lives in the algorithm (``_last_model_step``), so it survives ``save``/``load`` and
    several ``learn()`` calls; the callback holds none. It logs nothing itself: the algorithm's work
    methods record ``model/*`` keys.

    :param verbose: 1 prints one line per model update
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose=verbose)
        #: number of model updates triggered by this callback
        self.n_model_updates = 0

    def _init_callback(self) -> None:
        if not isinstance(self.model, SupportsModelRollouts):
            raise TypeError(
                f"ModelRolloutCallback needs an algorithm with model_train_freq, train_model() and rollout_model() "
                f"(e.g. SACWithModel), got {type(self.model).__name__}"
            )

    def _on_training_start(self) -> None:
        algo = self.model
        assert isinstance(algo, SupportsModelRollouts)
        if algo._last_model_step > algo.num_timesteps:  # learn(reset_num_timesteps=True) after an earlier run
            algo._last_model_step = algo.learning_starts - algo.model_train_freq

    def due(self) -> bool:
        """Whether a model update is due now.

        :return: ``True`` once ``num_timesteps >= learning_starts``, ``model_train_freq`` steps after the last
            update, with at least :data:`MIN_REAL_TRANSITIONS` real transitions stored
        """
        algo = self.model
        assert isinstance(algo, SupportsModelRollouts)
        buffer = getattr(algo, "replay_buffer", None)
        n_real = buffer.size() if buffer is not None else 0
        return (
            algo.num_timesteps >= algo.learning_starts
            and algo.num_timesteps - algo._last_model_step >= algo.model_train_freq
            and n_real >= MIN_REAL_TRANSITIONS
        )

    def _on_step(self) -> bool:
        if not self.due():
            return True
        algo = self.model
        assert isinstance(algo, SupportsModelRollouts)
        algo._last_model_step = algo.num_timesteps
        fit = algo.train_model()
        roll = algo.rollout_model()
        self.n_model_updates += 1
        if self.verbose >= 1:
            print(
                f"[model] step {algo.num_timesteps}: holdout_r2={fit.get('holdout_r2', float('nan')):.3f} "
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
