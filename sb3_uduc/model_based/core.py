"""The model-based wrapper of an SB3 off-policy learner: MBPO (paper Algorithm 1 / Appendix Algorithm 3).

:class:`ModelBasedMixin` goes first in the bases of a learner (``class TD3WithModel(ModelBasedMixin, TD3)``) and
adds, without touching the learner's own update:

* a :class:`~sb3_uduc.dynamics.ProbabilisticEnsemble` and its :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`
  (loss ``nll`` = plain MBPO, ``l2``, ``fdiv`` or ``uduc``), fitted on the REAL replay buffer;
* a separate synthetic buffer (:class:`~sb3_uduc.buffers.ModelReplayBuffer`) filled by
  :class:`~sb3_uduc.model_env.ModelEnv` rollouts of the current policy, scheduled by
  :class:`~sb3_uduc.callbacks.ModelRolloutCallback` (added to ``learn()`` automatically);
* mixed sampling: during ``train()`` the learner's ``self.replay_buffer`` is a
  :class:`~sb3_uduc.buffers.MixedReplaySampler` (``real_ratio`` real rows, the rest synthetic) -- every SB3 /
  sb3-contrib off-policy ``train()`` samples through ``self.replay_buffer.sample(batch_size, env=...)``;
  everywhere else it is the real buffer, so ``save_replay_buffer`` and the model fit only ever see real data;
* ``model/*`` and ``time/*`` logging, ``n_threads`` and the slow-run warning (:mod:`sb3_uduc.cpu`), the
  finiteness guards (:mod:`sb3_uduc.guards`), zoo-config defaults, and save/load of the ensemble and its
  resume state (:class:`~sb3_uduc.model_based.persistence.ModelPersistence`).

A learner class declares its explicit constructor (the base algorithm's arguments plus the model options of
:mod:`sb3_uduc.model_based.options`), decorated with
:func:`~sb3_uduc.model_based.options.records_passed_arguments`, whose body is
``self._init_model_based(locals(), kwargs)``; see :mod:`sb3_uduc.learners.td3` for a complete one.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.utils import update_learning_rate

from sb3_uduc.buffers import MixedReplaySampler, ModelReplayBuffer, sample_observations
from sb3_uduc.callbacks import ModelRolloutCallback, rollout_length
from sb3_uduc.cpu import resolve_threads, slow_run_warning, torch_threads
from sb3_uduc.guards import RealTransitionCheck, check_ensemble_finite
from sb3_uduc.model_based.environment import env_id_of, is_env_like, make_env
from sb3_uduc.model_based.options import (
    NEUTRAL_KWARGS,
    ZOO_OPTIONS,
    UnknownOptionError,
    declared_signature,
    passed_arguments,
)
from sb3_uduc.model_based.persistence import ModelPersistence
from sb3_uduc.model_env import ModelEnv, PredictionBounds

if TYPE_CHECKING:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    _Base = OffPolicyAlgorithm
else:
    _Base = object

__all__ = ["ModelBasedMixin"]

SelfModelBased = TypeVar("SelfModelBased", bound="ModelBasedMixin")

#: Rows per policy forward pass during model rollouts (see ``ModelBasedMixin._policy_fn``).
_POLICY_CHUNK_ROWS = 16384


def _progress_bar_available() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


class ModelBasedMixin(ModelPersistence, RealTransitionCheck, _Base):
    """MBPO machinery for an SB3 off-policy algorithm (see the module docstring); first in the bases.

    Class attributes a learner sets: :attr:`model_defaults` (its model options and their defaults),
    :attr:`zoo_name` (its zoo YAML ``zoo_configs/<zoo_name>.yml`` and its train-CLI / rl_zoo3 name) and
    :attr:`update_timing_key` (the ``timings`` / ``time/*`` key of its gradient updates).
    """

    #: the learner's model options and their defaults (the constructor's keyword arguments beyond the base's)
    model_defaults: ClassVar[Mapping[str, Any]] = {}
    #: zoo config ``zoo_configs/<zoo_name>.yml``, train CLI ``--algo`` and rl_zoo3 name
    zoo_name: ClassVar[str] = ""
    #: ``timings`` key (and ``time/<key>`` log key) of the learner's own gradient updates
    update_timing_key: ClassVar[str] = "train_s"
    #: the learner's name in messages (``"SAC"``: "its SAC updates")
    learner_label: ClassVar[str] = ""

    ensemble: Any
    trainer: Any
    env_id: str | None
    synthetic_buffer: ModelReplayBuffer | None
    model_env: ModelEnv | None
    timings: dict[str, float]

    # ------------------------------------------------------------------ construction
    def _init_model_based(self, arguments: Mapping[str, Any], extra: Mapping[str, Any]) -> None:
        """The body of every learner's constructor: validate, apply zoo defaults, build the base and the model.

        :param arguments: ``locals()`` of the constructor (its named arguments)
        :param extra: its ``**kwargs`` (only unknown names end up there: refused)
        """
        from sb3_uduc.hyperparams import validate_hyperparams

        name = type(self).__name__
        kwargs, named = passed_arguments(self, arguments, extra)
        policy, env = named["policy"], named["env"]
        kwargs.pop("policy", None)
        kwargs.pop("env", None)
        kwargs = validate_hyperparams(kwargs, f"{name} keyword argument")
        init_setup_model = bool(kwargs.pop("_init_setup_model", True))
        if env is None and is_env_like(policy, self.policy_aliases):
            policy, env = "MlpPolicy", policy
        if env is None and init_setup_model:
            raise ValueError(f"{name} needs an environment: {name}(env) or {name}(policy, env)")
        zoo_variant = kwargs.pop("zoo_variant", "auto")
        zoo_conf = kwargs.pop("zoo_conf", None)
        self.check_kwargs(kwargs)

        env_id = env_id_of(env) if env is not None else None
        zoo = self._zoo_defaults(env_id, kwargs, zoo_variant, zoo_conf) if init_setup_model else {}
        zoo_policy = zoo.pop("policy", None)
        if zoo_policy is not None and policy == "MlpPolicy":
            policy = zoo_policy
        #: the zoo entry that supplied the defaults (``None``: none); ``learn()`` then shows a progress bar
        self.zoo_entry: str | None = None
        if zoo:
            from sb3_uduc.config import config_key

            self.zoo_entry = config_key(env_id or "", None if zoo_variant == "auto" else zoo_variant)
        defaults = {k: v for k, v in named.items() if k not in ("policy", "env", "_init_setup_model")}
        for key in ZOO_OPTIONS:
            defaults.pop(key, None)
        params: dict[str, Any] = {**defaults, **zoo, **kwargs}
        model_params = {k: params.pop(k) for k in self.model_defaults}

        if isinstance(env, str):
            env = make_env(env)
        super().__init__(policy, env, _init_setup_model=False, **params)  # type: ignore[call-arg]

        self.env_id = env_id
        for key, value in model_params.items():
            setattr(self, key, value)
        self._check_model_options()
        self.ensemble = None
        self.trainer = None
        self.synthetic_buffer = None
        self.model_env = None
        #: schedule state of the rollout callback (env step of the last model update)
        self._last_model_step = int(self.learning_starts) - int(self.model_train_freq)
        self._n_model_updates = 0
        #: cumulative wall time (s) of model training, model rollouts and the learner's updates
        self.timings = {"model_train_s": 0.0, "rollout_s": 0.0, self.update_timing_key: 0.0}
        self._saved_rng_state: dict[str, Any] | None = None
        self._obs_groups: dict[str, tuple[int, int]] | None = None
        if init_setup_model:
            self._setup_model()

    @classmethod
    def base_kwarg_names(cls) -> list[str]:
        """The base algorithm's keyword arguments that the constructor passes on.

        :return: names in signature order (without ``policy``, ``env``, ``_init_setup_model``)
        """
        skip = {"self", "policy", "env", "_init_setup_model", "kwargs", *cls.model_defaults, *ZOO_OPTIONS}
        return [p for p in declared_signature(cls).parameters if p not in skip]

    @classmethod
    def valid_kwargs(cls) -> list[str]:
        """Every keyword argument the constructor accepts (the base algorithm's, the model options, ``zoo_*``).

        :return: sorted names
        """
        skip = {"self", "policy", "env", "_init_setup_model", "kwargs"}
        return sorted(p for p in declared_signature(cls).parameters if p not in skip)

    @classmethod
    def check_kwargs(cls, kwargs: Mapping[str, Any]) -> None:
        """Reject unknown keyword arguments with one error that lists the valid ones.

        :param kwargs: keyword arguments to check
        :raises UnknownOptionError: for any unknown name
        """
        valid = cls.valid_kwargs()
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            from sb3_uduc.config import describe_unknown

            raise UnknownOptionError(
                f"{cls.__name__} got unknown option(s) {describe_unknown(unknown, valid)}; "
                f"valid options: {', '.join(valid)}"
            )

    @classmethod
    def _zoo_defaults(
        cls, env_id: str | None, kwargs: Mapping[str, Any], variant: str | None, conf: Any
    ) -> dict[str, Any]:
        from sb3_uduc.config import ZooEntryNotFoundError, load_zoo_config

        if variant is None or env_id is None:
            if variant not in (None, "auto") and env_id is None:
                raise ValueError(f"zoo_variant={variant!r} needs an env with an ID (env.spec.id)")
            return {}
        if variant == "auto":
            if set(kwargs) - NEUTRAL_KWARGS:
                return {}
            try:
                return load_zoo_config(env_id, conf=conf, variant=None, algo=cls.zoo_name)
            except (ZooEntryNotFoundError, FileNotFoundError):
                return {}
        return load_zoo_config(env_id, conf=conf, variant=variant, algo=cls.zoo_name)

    def _check_model_options(self) -> None:
        from sb3_uduc.dynamics.losses import LOSS_NAMES

        if self.model_loss not in LOSS_NAMES:
            raise ValueError(
                f"unknown model_loss {self.model_loss!r}; valid choices: {', '.join(LOSS_NAMES)}"
            )
        for name in (
            "ensemble_size",
            "model_batch_size",
            "model_train_freq",
            "rollouts_per_step",
            "epoch_length",
        ):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 0.0 <= float(self.real_ratio) <= 1.0:
            raise ValueError(f"real_ratio must be in [0, 1], got {self.real_ratio!r}")
        if float(self.retain_epochs) <= 0:
            raise ValueError(f"retain_epochs must be > 0, got {self.retain_epochs!r}")
        rollout_length(0, list(self.rollout_schedule))  # validates the schedule
        if isinstance(self.reg_coef, Mapping) and self.model_loss not in self.reg_coef:
            raise ValueError(
                f"reg_coef mapping has no entry for model_loss={self.model_loss!r}; it has: {', '.join(self.reg_coef)}"
            )
        if self.rollout_bound_margin is not None and not float(self.rollout_bound_margin) >= 0:
            raise ValueError(f"rollout_bound_margin must be None or >= 0, got {self.rollout_bound_margin!r}")
        resolve_threads(self.n_threads, "cpu")  # validates
        if not (self.termination_fn in ("auto", None) or callable(self.termination_fn)):
            raise ValueError(
                f"termination_fn must be 'auto', None or a callable, got {self.termination_fn!r}"
            )

    # ------------------------------------------------------------------ setup
    def _setup_model(self) -> None:
        super()._setup_model()
        self._apply_ent_coef_lr()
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
        trainer_kwargs: dict[str, Any] = {
            "loss": self.model_loss,
            "reg_coef": self._resolved_reg_coef(),
            "uduc_tau": float(self.uduc_tau),
            "self_regularization": bool(self.self_regularization),
            "lr": float(self.model_lr),
            "batch_size": int(self.model_batch_size),
            "max_epochs": None if self.model_max_epochs is None else int(self.model_max_epochs),
            "max_steps": None if self.model_max_steps is None else int(self.model_max_steps),
            "task": self._reg_task(),
            "seed": None if self.seed is None else int(self.seed) + 1,
        }
        if self.target_rho is not None:
            trainer_kwargs["target_rho"] = float(self.target_rho)
        trainer_kwargs.update(dict(self.trainer_kwargs or {}))
        self.trainer = EnsembleTrainer(self.ensemble, **trainer_kwargs)
        self.synthetic_buffer = ModelReplayBuffer(
            self._synthetic_capacity(self._current_rollout_length()), obs_space, act_space, device=self.device
        )
        self._build_model_env()
        self._restore_rng_state()

    def _apply_ent_coef_lr(self) -> None:
        """Set the entropy temperature's learning rate to ``ent_coef_lr`` (learners with one)."""
        ent_coef_lr = getattr(self, "ent_coef_lr", None)
        optimizer = getattr(self, "ent_coef_optimizer", None)
        if ent_coef_lr is not None and optimizer is not None:
            update_learning_rate(optimizer, float(ent_coef_lr))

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

    def _reg_task(self) -> str | None:
        if self.env_id is None:
            return None
        from sb3_uduc.dynamics.trainer import default_reg_coef

        try:
            default_reg_coef(self.env_id, self.model_loss)
        except KeyError:
            return None
        return self.env_id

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

    # ------------------------------------------------------------------ model work (called by the callback)
    def _record(self, values: Mapping[str, float], prefix: str = "model/") -> None:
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
        return self.policy._predict(obs, deterministic=False)

    def _policy_fn(self) -> Callable[[th.Tensor], th.Tensor]:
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

    # ------------------------------------------------------------------ learner hooks
    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """The learner's own ``train()``, sampling mixed real/synthetic batches (``real_ratio`` real).

        :param gradient_steps: number of gradient steps
        :param batch_size: batch size of the learner's update
        """
        real = self.replay_buffer
        assert real is not None and self.synthetic_buffer is not None
        self.replay_buffer = MixedReplaySampler(real, self.synthetic_buffer, float(self.real_ratio))  # type: ignore[assignment]
        t0 = time.perf_counter()
        try:
            self._learner_train(gradient_steps, batch_size)
        finally:
            self.replay_buffer = real
        key = self.update_timing_key
        self.timings[key] += time.perf_counter() - t0
        self.logger.record(f"time/{key}", self.timings[key])
        self.logger.record("time/model_train_s", self.timings["model_train_s"])
        self.logger.record("time/model_rollout_s", self.timings["rollout_s"])

    def _learner_train(self, gradient_steps: int, batch_size: int) -> None:
        """The learner's gradient steps (its own ``train()``; SACWithModel may use the fast SAC update).

        :param gradient_steps: number of gradient steps
        :param batch_size: batch size
        """
        super().train(gradient_steps, batch_size)

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        super()._update_learning_rate(optimizers)
        self._apply_ent_coef_lr()

    def learn(  # type: ignore[override]
        self: SelfModelBased,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool | None = None,
    ) -> SelfModelBased:
        """Train: SB3's loop plus the :class:`~sb3_uduc.callbacks.ModelRolloutCallback`.

        On a CPU device it runs with ``n_threads`` torch threads (default 1) and, before the first env step,
        warns once when the run's gradient updates are estimated (from a quick measurement) to take more than
        an hour (:func:`sb3_uduc.cpu.slow_run_warning`), naming the CPU-sized zoo entry.

        :param total_timesteps: env steps (``None``: ``n_timesteps`` from the zoo config)
        :param callback: callback(s) of the user (a callback, a list, a function or ``None``)
        :param log_interval: log every ``log_interval`` episodes
        :param tb_log_name: tensorboard run name (``None``: the class name)
        :param reset_num_timesteps: reset the step counter (SB3's meaning)
        :param progress_bar: show SB3's progress bar (tqdm + rich); ``None`` (default): shown for a model
            configured from a zoo entry (``zoo_entry``), not otherwise
        :return: self
        """
        if total_timesteps is None:
            if self.n_timesteps is None:
                raise ValueError(
                    "learn() needs total_timesteps: this model has no n_timesteps (it comes from a zoo config entry)"
                )
            total_timesteps = int(self.n_timesteps)
        callbacks: list[BaseCallback] = [ModelRolloutCallback(verbose=self.verbose)]
        if isinstance(callback, list):
            callbacks.extend(callback)
        elif isinstance(callback, BaseCallback):
            callbacks.append(callback)
        elif callback is not None:
            callbacks.append(ConvertCallback(callback))
        if progress_bar is None:
            progress_bar = self.zoo_entry is not None and _progress_bar_available()
        with torch_threads(resolve_threads(self.n_threads, self.device)):
            slow_run_warning(self, int(total_timesteps), self._cpu_entry_call())
            return super().learn(  # type: ignore[call-arg]
                total_timesteps=int(total_timesteps),
                callback=CallbackList(callbacks),
                log_interval=log_interval,
                tb_log_name=tb_log_name or type(self).__name__,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )

    def _cpu_entry_call(self) -> str | None:
        """``<Class>("<id>", zoo_variant="cpu")`` when the learner's bundled zoo file has a CPU entry for the env."""
        if self.env_id is None or (self.zoo_entry or "").endswith("@cpu"):
            return None
        from sb3_uduc.config import ZooEntryNotFoundError, raw_zoo_entry

        try:
            raw_zoo_entry(self.env_id, variant="cpu", algo=self.zoo_name)
        except (ZooEntryNotFoundError, FileNotFoundError, ValueError):
            return None
        return f'{type(self).__name__}("{self.env_id}", zoo_variant="cpu") (or --variant cpu on the command line)'

    # attributes set from the model options (see the learner's docstring)
    if TYPE_CHECKING:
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
