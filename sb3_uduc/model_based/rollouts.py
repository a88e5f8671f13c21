"""The dynamics side of the model-based learners: ensemble, trainer, synthetic buffer, ModelEnv rollouts.

:class:`ModelRollouts` is a base of :class:`~sb3_uduc.model_based.ModelBasedMixin`: it builds the
:class:`~sb3_uduc.dynamics.ProbabilisticEnsemble`, its :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`, the
synthetic :class:`~sb3_uduc.buffers.ModelReplayBuffer` and the :class:`~sb3_uduc.model_env.ModelEnv`
(:meth:`ModelRollouts._setup_dynamics`), owns the schedule of the model updates
(:meth:`ModelRollouts.model_update_due`, :meth:`ModelRollouts.update_model`, which the
:class:`~sb3_uduc.callbacks.ModelRolloutCallback` calls after every env step) and does their two pieces of work:
:meth:`ModelRollouts.train_model` (fit on the REAL buffer) and :meth:`ModelRollouts.rollout_model` (roll the
policy out in the model into the synthetic buffer), logging ``model/*``. A learner whose policy explores differently from its ``_predict(obs, deterministic=False)``
overrides :meth:`ModelRollouts._rollout_actions` (TD3 adds its exploration noise).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_uduc.buffers import ModelReplayBuffer, sample_observations
from sb3_uduc.callbacks import MIN_REAL_TRANSITIONS, rollout_length
from sb3_uduc.guards import check_ensemble_finite
from sb3_uduc.model_env.bounds import PredictionBounds
from sb3_uduc.model_env.model_env import ModelEnv

if TYPE_CHECKING:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    from sb3_uduc.dynamics.losses import Loss

    _Base = OffPolicyAlgorithm
else:
    _Base = object

__all__ = ["ModelRollouts"]

#: Rows per policy forward pass during model rollouts (see ``ModelRollouts._policy_fn``).
_POLICY_CHUNK_ROWS = 16384


class ModelRollouts(_Base):
    """Ensemble, trainer, synthetic buffer and model rollouts of a model-based learner (see the module docstring).

    It reads the model options (``ensemble_size``, ``model_loss``, ``rollouts_per_step``, ...) as attributes of
    the learner; :class:`~sb3_uduc.model_based.ModelBasedMixin` sets them.
    """

    ensemble: Any
    trainer: Any
    env_id: str | None
    synthetic_buffer: ModelReplayBuffer | None
    model_env: ModelEnv | None
    timings: dict[str, float]
    _n_model_updates: int
    _last_model_step: int
    _obs_groups: dict[str, tuple[int, int]] | None
    # attributes set from the model options (see the learner's docstring)
    model_loss: str
    ensemble_size: int
    model_hidden: Sequence[int]
    model_lr: float
    model_batch_size: int
    model_train_freq: int
    model_max_epochs: int | None
    model_max_steps: int | None
    rollouts_per_step: int
    rollout_schedule: Sequence[float]
    epoch_length: int
    real_ratio: float
    retain_epochs: float
    synthetic_buffer_size: int | None
    reg_coef: float | Mapping[str, float] | None
    uduc_tau: float
    target_rho: float | None
    self_regularization: bool
    rollout_use_target: bool
    rollout_deterministic: bool
    rollout_bound_margin: float | None
    termination_fn: str | Callable[[Any], Any] | None
    model_kwargs: Mapping[str, Any] | None
    trainer_kwargs: Mapping[str, Any] | None
    n_threads: int | str | None
    n_timesteps: int | None

    if TYPE_CHECKING:

        def _restore_rng_state(self) -> None:
            """Defined by :class:`~sb3_uduc.model_based.persistence.ModelPersistence`."""

    def _setup_dynamics(self) -> None:
        """Build the ensemble, its trainer, the synthetic buffer and the model env (after the learner's setup)."""
        obs_space, act_space = self.observation_space, self.action_space
        if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
            raise ValueError(f"{type(self).__name__} needs a flat Box observation space, got {obs_space}")
        from sb3_uduc.dynamics import ProbabilisticEnsemble
        from sb3_uduc.dynamics.trainer import EnsembleTrainer

        assert act_space.shape is not None
        self.ensemble = ProbabilisticEnsemble(
            int(obs_space.shape[0]),
            int(act_space.shape[0]),
            ensemble_size=int(self.ensemble_size),
            hidden_sizes=tuple(int(h) for h in self.model_hidden),
            device=self.device,
            **dict(self.model_kwargs or {}),
        )
        loss, extra = self._model_loss(self.trainer_kwargs or {})
        trainer_kwargs: dict[str, Any] = {
            "loss": loss,
            "lr": float(self.model_lr),
            "batch_size": int(self.model_batch_size),
            "max_epochs": None if self.model_max_epochs is None else int(self.model_max_epochs),
            "max_steps": None if self.model_max_steps is None else int(self.model_max_steps),
            "seed": None if self.seed is None else int(self.seed) + 1,
        }
        if self.target_rho is not None:
            trainer_kwargs["target_rho"] = float(self.target_rho)
        trainer_kwargs.update(extra)
        self.trainer = EnsembleTrainer(self.ensemble, **trainer_kwargs)
        self.synthetic_buffer = ModelReplayBuffer(
            self._synthetic_capacity(self._current_rollout_length()), obs_space, act_space, device=self.device
        )
        self._build_model_env()
        self._restore_rng_state()

    def _model_loss(self, trainer_kwargs: Mapping[str, Any]) -> tuple[Loss, dict[str, Any]]:
        """The ensemble's loss object, and the trainer's other extra arguments.

        ``model_loss``, ``reg_coef`` (Table 5 for the task when ``None``), ``uduc_tau`` and
        ``self_regularization`` give the loss; the loss options in ``trainer_kwargs`` (``nll_reduction``,
        ``fdiv_squash``, ...) override or add to them, and a loss object there as ``loss`` is used as it is.

        :param trainer_kwargs: the learner's ``trainer_kwargs``
        :return: ``(a Loss, the other trainer_kwargs)``
        """
        from sb3_uduc.dynamics.losses import Loss
        from sb3_uduc.dynamics.objective import build_loss, split_loss_options

        options, rest = split_loss_options(trainer_kwargs)
        loss = rest.pop("loss", self.model_loss)
        if isinstance(loss, Loss):
            return build_loss(loss, **options), rest
        flat = {
            "reg_coef": self._resolved_reg_coef(),
            "uduc_tau": float(self.uduc_tau),
            "self_regularization": bool(self.self_regularization),
            **options,
        }
        if flat["reg_coef"] is None:
            flat["reg_coef"] = self._table5_reg_coef(loss)
        return build_loss(loss, **flat), rest

    def _build_model_env(self) -> None:
        self.model_env = ModelEnv(
            self.ensemble,
            self.observation_space,  # type: ignore[arg-type]
            self.action_space,  # type: ignore[arg-type]
            termination_fn=self._resolved_termination_fn(),
            use_target=bool(self.rollout_use_target),
            deterministic=bool(self.rollout_deterministic),
            seed=None if self.seed is None else int(self.seed) + 2,
        )

    def _resolved_termination_fn(self) -> Callable[[Any], Any] | None:
        if self.termination_fn is None or callable(self.termination_fn):
            return self.termination_fn  # type: ignore[return-value]
        if self.env_id is None:
            warnings.warn(
                f"{type(self).__name__}: the env has no ID; model rollouts never terminate",
                UserWarning,
                stacklevel=3,
            )
            return None
        from sb3_uduc.envs import termination_fn

        return termination_fn(self.env_id)

    def _table5_reg_coef(self, loss: str) -> float | None:
        """Table 5's coefficient of the env's task for ``loss`` (:func:`sb3_uduc.envs.default_reg_coef`), or
        ``None`` (no env ID, a task without a row, an unknown loss): the loss's own default then."""
        if self.env_id is None:
            return None
        from sb3_uduc.dynamics.losses import loss_class
        from sb3_uduc.envs.specs.reg_coef import default_reg_coef

        try:
            return default_reg_coef(self.env_id, loss_class(loss).name)
        except (KeyError, ValueError):
            return None

    def _resolved_reg_coef(self) -> float | None:
        if isinstance(self.reg_coef, Mapping):
            return float(self.reg_coef[self.model_loss])
        return None if self.reg_coef is None else float(self.reg_coef)

    def _current_rollout_length(self) -> int:
        return rollout_length(self.num_timesteps / int(self.epoch_length), list(self.rollout_schedule))

    def _synthetic_capacity(self, length: int) -> int:
        if self.synthetic_buffer_size is not None:
            return int(self.synthetic_buffer_size)
        per_epoch = int(self.rollouts_per_step) * int(self.epoch_length) * int(length)
        return max(1, int(float(self.retain_epochs) * per_epoch))

    # ------------------------------------------------------------------ schedule (called by the callback)
    def sync_model_schedule(self) -> None:
        """At the start of ``learn()``: restart the schedule when the step counter was reset below it
        (``learn(reset_num_timesteps=True)`` after an earlier run); otherwise (a resumed run) it goes on."""
        if self._last_model_step > self.num_timesteps:
            self._last_model_step = int(self.learning_starts) - int(self.model_train_freq)

    def model_update_due(self) -> bool:
        """Whether a model update is due now (MBPO's ``i mod F_model == 0``, counted from ``learning_starts``).

        :return: ``True`` once ``num_timesteps >= learning_starts``, ``model_train_freq`` steps after the last
            update, with at least :data:`~sb3_uduc.callbacks.MIN_REAL_TRANSITIONS` real transitions stored
        """
        buffer = self.replay_buffer
        n_real = buffer.size() if buffer is not None else 0
        return (
            self.num_timesteps >= self.learning_starts
            and self.num_timesteps - self._last_model_step >= self.model_train_freq
            and n_real >= MIN_REAL_TRANSITIONS
        )

    def update_model(self) -> tuple[dict[str, float], dict[str, float]]:
        """One model update now: :meth:`train_model`, then :meth:`rollout_model`; the schedule restarts here.

        :return: the statistics of the fit and of the rollouts
        """
        self._last_model_step = self.num_timesteps
        return self.train_model(), self.rollout_model()

    # ------------------------------------------------------------------ model work
    def _record(self, values: Mapping[str, float], prefix: str = "model/") -> None:
        # BaseAlgorithm._logger: unset until learn() (the `logger` property would fail); nothing to record then
        if getattr(self, "_logger", None) is None:
            return
        for key, value in values.items():
            self.logger.record(prefix + key, value)

    def train_model(self) -> dict[str, float]:
        """Fit the ensemble on the REAL replay buffer (one trainer round; it also moves the target networks).

        :return: the trainer's statistics (``holdout_mse``, ``train_loss``, ``disagreement``, ...)
        """
        assert self.replay_buffer is not None and self.trainer is not None
        check_ensemble_finite(self.ensemble, f"model fit at env step {self.num_timesteps}")
        t0 = time.perf_counter()
        stats = self.trainer.fit_buffer(self.replay_buffer)
        elapsed = time.perf_counter() - t0
        self.timings["model_train_s"] += elapsed
        self._n_model_updates += 1
        stats = {**stats, **self._group_r2()}
        #: statistics of the last model update (the trainer's plus per-group R^2); read by benchmarks
        self.last_model_stats = {**stats, "num_timesteps": float(self.num_timesteps)}
        self._record({**stats, "train_time_s": elapsed, "n_updates": float(self._n_model_updates)})
        return stats

    def _observation_groups(self) -> dict[str, tuple[int, int]]:
        """The task's observation groups (dm_control keys -> flat slices); ``{}`` for other envs."""
        if self._obs_groups is None:
            groups: dict[str, tuple[int, int]] = {}
            try:
                unwrapped = self.env.get_attr("unwrapped", [0])[0] if self.env is not None else None
                groups = dict(getattr(unwrapped, "observation_groups", None) or {})
            except Exception:  # pragma: no cover - exotic VecEnvs
                groups = {}
            self._obs_groups = groups
        return self._obs_groups

    def _group_r2(self) -> dict[str, float]:
        """``holdout_r2_<group>`` (mean over the group's delta-obs dims) and ``holdout_r2_reward``."""
        r2 = getattr(self.trainer, "last_r2", None)
        if r2 is None:
            return {}
        out = {"holdout_r2_reward": float(r2[-1])}
        groups = self._observation_groups()
        if len(groups) > 1:
            for name, (start, stop) in groups.items():
                out[f"holdout_r2_{name}"] = float(th.nanmean(r2[start:stop]))
        return out

    def _rollout_actions(self, obs: th.Tensor) -> th.Tensor:
        """The policy's actions (scaled to ``[-1, 1]``) on model states: a sample of its exploration policy.

        :param obs: observations (normalized when the env is a ``VecNormalize``)
        :return: actions
        """
        # BasePolicy._predict: the policy's action on a batch of observation tensors, with no numpy round trip
        return self.policy._predict(obs, deterministic=False)

    def _policy_fn(self) -> Callable[[th.Tensor], th.Tensor]:
        # SB3's VecNormalize of the training env (None without one): the policy acts on normalized observations
        vec_norm = self._vec_normalize_env

        def act(obs: th.Tensor) -> th.Tensor:
            if vec_norm is not None:
                obs = th.as_tensor(vec_norm.normalize_obs(obs.cpu().numpy()), device=self.device)
            if len(obs) <= _POLICY_CHUNK_ROWS:
                return self._rollout_actions(obs)
            # Chunked: the hidden activations of 100k rows (100 MB per layer) do not fit in cache; measured
            # on 2 CPU cores, a 2x256 actor on 100k rows takes 0.34-0.72 s in one call, 0.19-0.22 s in chunks.
            return th.cat([self._rollout_actions(chunk) for chunk in obs.split(_POLICY_CHUNK_ROWS)])

        return act

    @th.no_grad()
    def rollout_model(self) -> dict[str, float]:
        """Roll the current policy out in the model from real start states into the synthetic buffer.

        ``rollouts_per_step * model_train_freq`` start states are sampled from the real buffer; the rollout
        length follows ``rollout_schedule``; the model buffer is resized to the ``retain_epochs`` rule first.
        Predictions outside the real data's range (``rollout_bound_margin``) are cut like non-finite ones.

        :return: ``rollout_length``, ``rollout_mean_length``, ``num_starts``, ``num_added``, ``nonfinite``,
            ``rollout_out_of_range``, ``terminated``, ``synthetic_size``, ``rollout_time_s``
        """
        assert (
            self.replay_buffer is not None
            and self.synthetic_buffer is not None
            and self.model_env is not None
        )
        check_ensemble_finite(self.ensemble, f"model rollout at env step {self.num_timesteps}")
        t0 = time.perf_counter()
        self.model_env.set_bounds(self._prediction_bounds())
        length = self._current_rollout_length()
        self.synthetic_buffer.resize(self._synthetic_capacity(length))
        num_starts = int(self.rollouts_per_step) * int(self.model_train_freq)
        starts = sample_observations(self.replay_buffer, num_starts)
        self.policy.set_training_mode(False)
        batch = self.model_env.rollout(self._policy_fn(), starts, length)
        self.synthetic_buffer.add_batch(batch.obs, batch.next_obs, batch.actions, batch.rewards, batch.dones)
        elapsed = time.perf_counter() - t0
        self.timings["rollout_s"] += elapsed
        stats = {
            "rollout_length": float(length),
            "rollout_mean_length": batch.mean_length,
            "num_starts": float(num_starts),
            "num_added": float(len(batch)),
            "nonfinite": float(batch.num_nonfinite),
            "rollout_out_of_range": float(batch.num_out_of_range),
            "terminated": float(batch.num_terminated),
            "synthetic_size": float(self.synthetic_buffer.size()),
            "rollout_time_s": elapsed,
        }
        self.last_model_stats = {**getattr(self, "last_model_stats", {}), **stats}
        self._record(stats)
        return stats

    def _prediction_bounds(self) -> PredictionBounds | None:
        """Bounds of the real buffer's observations, next observations and rewards (``rollout_bound_margin``)."""
        real = self.replay_buffer
        if self.rollout_bound_margin is None or real is None or real.size() == 0:
            return None
        n = real.buffer_size if real.full else real.pos
        obs_dim = self.observation_space.shape[0]  # type: ignore[index]
        parts = [real.observations[:n].reshape(-1, obs_dim)]
        if real.next_observations is not None:  # None with optimize_memory_usage
            parts.append(real.next_observations[:n].reshape(-1, obs_dim))
        observations = np.concatenate(parts)
        return PredictionBounds.from_data(
            observations, real.rewards[:n].reshape(-1), float(self.rollout_bound_margin)
        )
