"""The model-based wrapper of an SB3 off-policy learner: MBPO (paper Algorithm 1 / Appendix Algorithm 3).

:class:`ModelBasedMixin` goes first in the bases of a learner (``class TD3WithModel(ModelBasedMixin, TD3)``) and
adds, without touching the learner's own update:

* a :class:`~sb3_uduc.dynamics.ProbabilisticEnsemble` and its :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`
  (loss ``nll`` = plain MBPO, ``l2``, ``fdiv`` or ``uduc``), fitted on the REAL replay buffer, and a separate
  synthetic buffer (:class:`~sb3_uduc.buffers.ModelReplayBuffer`) filled by
  :class:`~sb3_uduc.model_env.ModelEnv` rollouts of the current policy
  (:class:`~sb3_uduc.model_based.rollouts.ModelRollouts`, which also owns the schedule), triggered by
  :class:`~sb3_uduc.callbacks.ModelRolloutCallback` (added to ``learn()`` automatically: SB3 runs callbacks
  after the env step and before it stores the step's transition, the point MBPO's schedule has always run at;
  see docs/ARCHITECTURE.md, "The env step");
* mixed sampling: the learner's ``self.replay_buffer`` is a :class:`~sb3_uduc.buffers.MixedReplayBuffer` (the
  mixed-sampling subclass of the class SB3 picked: :func:`~sb3_uduc.buffers.as_mixed`), SB3's storage of the
  real transitions whose ``sample()`` draws ``real_ratio`` real rows and the rest synthetic -- every SB3 /
  sb3-contrib off-policy ``train()`` samples through ``self.replay_buffer.sample(batch_size, env=...)``; it
  stores only real rows, so ``save_replay_buffer`` and the model fit only ever see real data;
* ``model/*`` and ``time/*`` logging, ``n_threads`` and the slow-run warning (:mod:`sb3_uduc.cpu`), the
  finiteness guards (:mod:`sb3_uduc.guards`), zoo-config defaults, and save/load of the ensemble and its
  resume state (:class:`~sb3_uduc.model_based.persistence.ModelPersistence`).

A learner class declares its explicit constructor (the base algorithm's arguments plus the model options of
:mod:`sb3_uduc.model_based.options`), decorated with
:func:`~sb3_uduc.model_based.options.records_passed_arguments`, whose body is
``self._init_model_based(locals(), kwargs)``; see :mod:`sb3_uduc.learners.td3` for a complete one.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar, Self, TypeVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.utils import update_learning_rate

from sb3_uduc.buffers import MixedSampling, ModelReplayBuffer, as_mixed
from sb3_uduc.callbacks import ModelRolloutCallback, rollout_length
from sb3_uduc.cpu import resolve_threads, slow_run_warning, torch_threads
from sb3_uduc.fast_sac.support import fast_update_applies
from sb3_uduc.guards import RealTransitionCheck
from sb3_uduc.model_based.environment import env_id_of, is_env_like, make_env
from sb3_uduc.model_based.options import (
    COMMON_MODEL_DEFAULTS,
    NEUTRAL_KWARGS,
    ZOO_OPTIONS,
    ModelOptions,
    UnknownOptionError,
    declared_signature,
    passed_arguments,
)
from sb3_uduc.model_based.persistence import ModelPersistence
from sb3_uduc.model_based.rollouts import ModelRollouts
from sb3_uduc.model_env.model_env import ModelEnv
from sb3_uduc.policies import layer_norm_policy_class

if TYPE_CHECKING:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    _Base = OffPolicyAlgorithm
else:
    _Base = object

__all__ = ["ModelBasedMixin"]

SelfModelBased = TypeVar("SelfModelBased", bound="ModelBasedMixin")


def _progress_bar_available() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


class ModelBasedMixin(ModelRollouts, ModelPersistence, RealTransitionCheck, _Base):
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
        from sb3_uduc.hyperparams.schema import validate_hyperparams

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
        # precedence: defaults < zoo entry < model_options < flat keywords
        options = kwargs.pop("model_options", None)
        defaults.pop("model_options", None)
        given = options.to_dict() if isinstance(options, ModelOptions) else dict(options or {})
        params: dict[str, Any] = {**COMMON_MODEL_DEFAULTS, **defaults, **zoo, **given, **kwargs}
        if isinstance(params.get("policy_kwargs"), Mapping):
            # SB3 writes into policy_kwargs (``use_sde`` for SAC): never into the caller's dict, which may be
            # reused for another learner whose policy does not take that key
            params["policy_kwargs"] = dict(params["policy_kwargs"])
        model_params = {k: params.pop(k) for k in self.model_defaults}

        if isinstance(env, str):
            env = make_env(env)
        if "device" in params:  # SB3 falls back from "cuda" to the CPU silently: warn
            from sb3_uduc.devices import resolve_device

            params["device"] = resolve_device(params["device"], f"{name}(device=...)")
        # SB3's constructor argument for subclasses that set attributes before _setup_model() builds the networks
        super().__init__(policy, env, _init_setup_model=False, **params)  # type: ignore[call-arg]

        self.env_id = env_id
        for key, value in model_params.items():
            setattr(self, key, value)
        self._check_model_options()
        self.ensemble = None
        self.trainer = None
        self.synthetic_buffer = None
        self.model_env = None
        #: schedule state of the model updates (env step of the last one; :meth:`model_update_due`)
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
        skip = {"self", "policy", "env", "_init_setup_model", "kwargs", "model_options", *cls.model_defaults}
        skip.update(ZOO_OPTIONS)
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
            try:
                entry = load_zoo_config(env_id, conf=conf, variant=None, algo=cls.zoo_name)
            except (ZooEntryNotFoundError, FileNotFoundError):
                return {}
            passed = sorted(set(kwargs) - NEUTRAL_KWARGS)
            if passed:
                warnings.warn(
                    f"{cls.__name__}({env_id!r}, {', '.join(passed)}=...) does not use the zoo entry {env_id!r}: "
                    f"arguments other than {', '.join(sorted(NEUTRAL_KWARGS))} switch it off. Use "
                    f"{cls.__name__}.from_zoo({env_id!r}, ...) to merge them into it, or zoo_variant=None for "
                    "the library defaults (and no warning)",
                    UserWarning,
                    stacklevel=5,
                )
                return {}
            return entry
        return load_zoo_config(env_id, conf=conf, variant=variant, algo=cls.zoo_name)

    @classmethod
    def from_zoo(
        cls,
        env: str,
        variant: str | None = None,
        conf: str | os.PathLike[str] | None = None,
        **overrides: Any,
    ) -> Self:
        """A learner configured from a zoo entry, with ``overrides`` merged into it (always).

        ``SACWithModel.from_zoo("UDUC/WalkerStand-v0", variant="cpu", model_loss="nll")`` is the CPU entry with
        plain NLL; the one-argument ``SACWithModel("UDUC/WalkerStand-v0")`` is ``from_zoo`` of the paper entry.

        :param env: the env ID (its entry in the learner's zoo YAML)
        :param variant: ``None`` or ``"paper"`` (the un-suffixed entry, Table 4) or a variant (``"cpu"``)
        :param conf: zoo YAML file to read instead of the learner's bundled one
        :param overrides: constructor arguments that replace the entry's (``policy`` too)
        :return: the learner
        :raises KeyError: when the file has no such entry (the message lists the entries it has)
        """
        policy = overrides.pop("policy", "MlpPolicy")
        return cls(policy, env, zoo_variant=variant or "paper", zoo_conf=conf, **overrides)  # type: ignore[call-arg]

    @property
    def model_options(self) -> ModelOptions:
        """The learner's model options (each attribute of the same name), as one checked object."""
        return ModelOptions(**{k: getattr(self, k) for k in COMMON_MODEL_DEFAULTS})

    def _check_model_options(self) -> None:
        self.model_options  # noqa: B018 -- builds (checks) every option and the reg_coef / model_loss pair
        rollout_length(0, list(self.rollout_schedule))  # validates the schedule
        resolve_threads(self.n_threads, "cpu")  # validates

    # ------------------------------------------------------------------ setup
    # SB3's pattern for an algorithm's construction (every SB3 algorithm overrides it; `load()` calls it too)
    def _setup_model(self) -> None:
        self._check_base_arguments()
        self.policy_class = layer_norm_policy_class(
            self.policy_class, self.policy_kwargs, type(self).__name__
        )
        super()._setup_model()
        self._apply_ent_coef_lr()
        self._setup_dynamics()
        self._mix_replay_buffer()

    def _mix_replay_buffer(self) -> MixedSampling:
        """The real replay buffer with mixed sampling, set from the learner's ``real_ratio``, ``gamma`` and
        synthetic buffer (the options stay the learner's: :meth:`train` sets them again before every update).

        SB3 builds the buffer (its class from ``replay_buffer_class``, ``n_steps``, ``replay_buffer_kwargs``);
        it becomes its mixed-sampling subclass over the same storage (:func:`~sb3_uduc.buffers.as_mixed`), so
        ``replay_buffer_class`` and the saved zips stay SB3's.

        :return: ``self.replay_buffer``
        """
        buffer = self.replay_buffer
        assert buffer is not None
        if not isinstance(buffer, MixedSampling):
            buffer = as_mixed(buffer)
            self.replay_buffer = buffer
        buffer.set_mixing(self.synthetic_buffer, float(self.real_ratio), gamma=float(self.gamma))
        return buffer

    def _check_base_arguments(self) -> None:
        """Refuse, before anything is built, the base algorithm's arguments that model-based training cannot use.

        The table of every argument and why it works or not is in ``docs/learners.md`` ("Arguments").

        :raises ValueError: for a non-flat observation space, an image or dict policy,
            ``optimize_memory_usage=True`` or a dict / HER replay buffer class
        """
        from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer

        name = type(self).__name__
        obs_space = self.observation_space
        if obs_space is not None and not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
            raise ValueError(
                f"{name} needs a flat Box observation space (the dynamics model predicts a vector), got {obs_space}"
            )
        for alias in ("CnnPolicy", "MultiInputPolicy"):
            refused = self.policy_aliases.get(alias)
            if (
                isinstance(self.policy_class, type)
                and refused is not None
                and issubclass(self.policy_class, refused)
            ):
                raise ValueError(
                    f"{name} does not support {alias} (the dynamics model works on flat vector observations); "
                    "valid policies: 'MlpPolicy' or another subclass of its policy class"
                )
        if self.optimize_memory_usage:
            raise ValueError(
                f"{name} does not support optimize_memory_usage=True: the model is fit on every stored "
                "transition's next observation, which that buffer does not keep at episode ends; "
                "use optimize_memory_usage=False"
            )
        buffer_class = self.replay_buffer_class
        if buffer_class is not None and (
            not (isinstance(buffer_class, type) and issubclass(buffer_class, ReplayBuffer))
            or issubclass(buffer_class, DictReplayBuffer)
        ):
            raise ValueError(
                f"{name} does not support replay_buffer_class={getattr(buffer_class, '__name__', buffer_class)}: "
                "the model is fit on a flat ReplayBuffer; valid choices: None, ReplayBuffer, NStepReplayBuffer "
                "or another subclass of ReplayBuffer (not DictReplayBuffer/HerReplayBuffer)"
            )

    def _apply_ent_coef_lr(self) -> None:
        """Set the entropy temperature's learning rate to ``ent_coef_lr`` (learners with one)."""
        ent_coef_lr = getattr(self, "ent_coef_lr", None)
        optimizer = getattr(self, "ent_coef_optimizer", None)
        if ent_coef_lr is not None and optimizer is not None:
            update_learning_rate(optimizer, float(ent_coef_lr))

    # ------------------------------------------------------------------ learner hooks
    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """The learner's own ``train()``; its ``self.replay_buffer.sample()`` gives mixed batches (``real_ratio`` real).

        :param gradient_steps: number of gradient steps
        :param batch_size: batch size of the learner's update
        """
        assert self.synthetic_buffer is not None
        self._mix_replay_buffer()
        t0 = time.perf_counter()
        self._learner_train(gradient_steps, batch_size)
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

    # SB3 calls it in every `train()` to apply the learning-rate schedule: the temperature's own rate is re-applied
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
        """Train: SB3's loop plus the :class:`~sb3_uduc.callbacks.ModelRolloutCallback` (first of the callbacks).

        On a CPU device it runs with ``n_threads`` torch threads (default 1) and, before the first env step,
        warns once when the run's gradient updates are estimated (from a quick measurement) to take more than
        three hours (:data:`sb3_uduc.cpu.SLOW_RUN_WARNING_S`, :func:`sb3_uduc.cpu.slow_run_warning`), naming the CPU-sized zoo entry.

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
            slow_run_warning(
                self, int(total_timesteps), self._cpu_entry_call(), fast=fast_update_applies(self)
            )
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
