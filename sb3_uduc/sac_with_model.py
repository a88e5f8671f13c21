"""SACWithModel: MBPO on Stable-Baselines3 (paper Algorithm 1 / Appendix Algorithm 3).

A subclass of SB3's :class:`~stable_baselines3.SAC` that reuses its policies, losses and ``train()``; it adds

* a :class:`~sb3_uduc.dynamics.ProbabilisticEnsemble` and its :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`
  (loss ``nll`` = plain MBPO, ``l2``, ``fdiv`` or ``uduc``),
* a separate synthetic replay buffer (:class:`~sb3_uduc.buffers.ModelReplayBuffer`) filled by
  :class:`~sb3_uduc.model_env.ModelEnv` rollouts, scheduled by :class:`~sb3_uduc.callbacks.ModelRolloutCallback`
  (added to ``learn()`` automatically),
* mixed sampling: during ``train()`` SAC's ``self.replay_buffer`` is temporarily a
  :class:`~sb3_uduc.buffers.MixedReplaySampler` (``real_ratio`` real rows, the rest synthetic); everywhere
  else it is the real buffer, so ``save_replay_buffer`` and the model fit only ever see real data.

>>> model = SACWithModel("UDUC/WalkerStand-v0", zoo_variant="cpu")   # doctest: +SKIP
>>> model.learn()                                                    # doctest: +SKIP
"""

from __future__ import annotations

import inspect
import io
import pathlib
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import update_learning_rate
from stable_baselines3.common.vec_env import VecEnv

from sb3_uduc.buffers import MixedReplaySampler, ModelReplayBuffer, sample_observations
from sb3_uduc.callbacks import ModelRolloutCallback, rollout_length
from sb3_uduc.cpu import resolve_threads, slow_run_warning, torch_threads
from sb3_uduc.fast_sac import fast_sac_train, use_fast_update
from sb3_uduc.guards import RealTransitionCheck, check_ensemble_finite
from sb3_uduc.model_env import ModelEnv, PredictionBounds

__all__ = ["MODEL_DEFAULTS", "SACWithModel", "UnknownOptionError"]

SelfSACWithModel = TypeVar("SelfSACWithModel", bound="SACWithModel")


class UnknownOptionError(TypeError, ValueError):
    """An unknown keyword argument (the message lists the valid ones); both a ``TypeError`` and a ``ValueError``."""


#: Model-side keyword arguments and their defaults (Table 4 of the paper where it gives a value).
MODEL_DEFAULTS: dict[str, Any] = {
    "model_loss": "uduc",
    "ensemble_size": 5,
    "model_hidden": (200, 200, 200, 200),
    "model_lr": 3e-4,
    "model_batch_size": 256,
    "model_train_freq": 250,
    "model_max_epochs": None,
    "model_max_steps": None,
    "rollouts_per_step": 400,
    "rollout_schedule": (20, 150, 1, 1),
    "epoch_length": 1000,
    "real_ratio": 0.05,
    "retain_epochs": 1,
    "synthetic_buffer_size": None,
    "reg_coef": None,
    "uduc_tau": 1.0,
    "target_rho": None,
    "self_regularization": True,
    "rollout_use_target": True,
    "rollout_deterministic": False,
    "rollout_bound_margin": 1.0,
    "termination_fn": "auto",
    "model_kwargs": None,
    "trainer_kwargs": None,
    "ent_coef_lr": None,
    "fast_update": True,
    "n_threads": "auto",
    "n_timesteps": None,
}

#: Keyword arguments that do not change the algorithm: passing only these still applies zoo defaults.
_NEUTRAL_KWARGS = frozenset({"verbose", "seed", "device", "tensorboard_log", "stats_window_size"})

#: Options that select the zoo-config defaults (not stored as hyperparameters).
_ZOO_OPTIONS = ("zoo_variant", "zoo_conf")


def _sac_kwarg_names() -> list[str]:
    params = inspect.signature(SAC.__init__).parameters
    return [p for p in params if p not in {"self", "policy", "env", "_init_setup_model"}]


def _env_id_of(env: Any) -> str | None:
    """The gymnasium ID behind a string, an Env or a VecEnv (``None`` when it has no spec)."""
    if isinstance(env, str):
        return env
    try:
        spec = env.get_attr("spec", [0])[0] if isinstance(env, VecEnv) else getattr(env, "spec", None)
    except Exception:  # pragma: no cover - exotic VecEnvs
        return None
    return getattr(spec, "id", None)


def _is_env_like(value: Any, policy_aliases: Mapping[str, Any]) -> bool:
    if isinstance(value, (gym.Env, VecEnv)):
        return True
    return isinstance(value, str) and value not in policy_aliases


def _make_env(env_id: str) -> gym.Env:
    from sb3_uduc.envs import make_env

    return make_env(env_id)


def _check_saved_zip(path: str | pathlib.Path | io.BufferedIOBase) -> None:
    """One clear error for a missing file or a zip that SACWithModel did not write (no ``ensemble.pth``)."""
    import zipfile

    if isinstance(path, (str, pathlib.Path)):
        given = pathlib.Path(path)
        found = given if given.is_file() else given.with_name(given.name + ".zip")
        if not found.is_file():
            raise FileNotFoundError(f"no saved model at {str(path)!r} (nor {found.name!r})")
        source: Any = found
    else:
        source = path
    try:
        position = source.tell() if not isinstance(source, pathlib.Path) else None
        with zipfile.ZipFile(source) as archive:
            names = set(archive.namelist())
        if position is not None:
            source.seek(position)
    except zipfile.BadZipFile as exc:
        raise ValueError(f"{path!r} is not a saved model (not a zip file: {exc})") from None
    if "ensemble.pth" not in names:
        raise ValueError(
            f"{path!r} holds no dynamics ensemble (no ensemble.pth): it was saved by a model-free algorithm "
            "such as SB3's SAC or sb3_uduc.FastSAC. Load it with that class (SAC.load / FastSAC.load); "
            "SACWithModel.load needs a zip written by SACWithModel.save"
        )


def _progress_bar_available() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


#: Rows per policy forward pass during model rollouts (see ``SACWithModel._policy_fn``).
_POLICY_CHUNK_ROWS = 16384


def synthetic_buffer_path(replay_buffer_path: str | pathlib.Path) -> pathlib.Path:
    """Where :meth:`SACWithModel.save_replay_buffer` puts the synthetic buffer beside the real one.

    :param replay_buffer_path: path given for the real buffer (``.pkl`` is added when it has no suffix, as
        SB3 does)
    :return: ``<stem>_synthetic.pkl`` in the same folder (``rb.pkl`` -> ``rb_synthetic.pkl``)
    """
    path = pathlib.Path(replay_buffer_path)
    if path.suffix == "":
        path = path.with_suffix(".pkl")
    return path.with_name(f"{path.stem}_synthetic.pkl")


class SACWithModel(RealTransitionCheck, SAC):
    """Soft Actor-Critic trained on model rollouts of a probabilistic ensemble (MBPO; UDUC paper Alg. 1 / 3).

    Construction: ``SACWithModel(env)`` (policy ``"MlpPolicy"``) or ``SACWithModel(policy, env, **kwargs)``.
    ``env`` may be an env ID (suite IDs such as ``"UDUC/WalkerWalk-damping5-v0"`` are registered on demand),
    a gymnasium env or a VecEnv. When the env ID has an entry in the bundled zoo config and nothing but
    ``verbose``/``seed``/``device``/``tensorboard_log``/``stats_window_size`` is passed, that entry (the
    paper's Table 4/5 settings) supplies the defaults and ``learn()`` without ``total_timesteps`` uses its
    ``n_timesteps``. ``zoo_variant="cpu"`` picks the CPU-sized entry (explicit kwargs still override).

    All SB3 :class:`~stable_baselines3.SAC` keyword arguments are accepted, plus (flat) model options:

    :param policy: policy class or name (``"MlpPolicy"``), or the env when ``env`` is omitted
    :param env: env ID, gymnasium env or VecEnv (flat ``Box`` observations and actions)
    :param model_loss: ensemble loss: ``"nll"`` (plain MBPO), ``"l2"``, ``"fdiv"`` or ``"uduc"``
    :param ensemble_size: number of members ``B`` (Table 4: 5, humanoid 7)
    :param model_hidden: hidden layer widths of each member (Table 4: 4 x 200)
    :param model_lr: Adam learning rate of the ensemble (3e-4)
    :param model_batch_size: rows per member per model gradient step (256)
    :param model_train_freq: env steps between model updates ``F_model`` (250)
    :param model_max_epochs: cap on epochs per model fit (``None``: holdout early stopping only)
    :param model_max_steps: cap on gradient steps per model fit (``None``: no cap); the CPU-sized configs use
        it to bound the time per model update (the model is warm-started, so training accumulates)
    :param rollouts_per_step: model rollouts started per env step; each update starts
        ``rollouts_per_step * model_train_freq`` rollouts (Table 4: 400 -> 100k)
    :param rollout_schedule: ``[epoch_a, epoch_b, len_a, len_b]`` rollout length, linear in the epoch
        (Table 4: ``[20, 150, 1, 1]``, humanoid ``[20, 300, 1, 25]``)
    :param epoch_length: env steps per epoch of the rollout schedule and of ``retain_epochs`` (1000, the
        episode length)
    :param real_ratio: fraction of each SAC batch drawn from the real buffer (MBPO: 0.05)
    :param retain_epochs: epochs of synthetic data kept (Table 4: 1, humanoid 5); the model buffer holds
        ``retain_epochs * epoch_length * rollouts_per_step * rollout_length`` transitions
    :param synthetic_buffer_size: fixed capacity of the model buffer, overriding the ``retain_epochs`` rule
    :param reg_coef: regularization coefficient of the loss, or a mapping ``{loss: coef}`` (the zoo configs
        hold Table 5 this way); ``None``: Table 5 for the task (fallback: the walker_walk row)
    :param uduc_tau: UDUC temperature ``tau``
    :param target_rho: Polyak rate ``rho`` of the ensemble's target networks (``None``: the trainer's default)
    :param self_regularization: include each member's own target sample in its UDUC contrast set
    :param rollout_use_target: roll out with the target parameters ``theta_bar`` (Algorithm 1, line 10)
    :param rollout_deterministic: roll out with the predicted mean instead of sampling
    :param rollout_bound_margin: cut model predictions (next observation or reward) outside the range of
        the real data seen so far, widened by this fraction of its width on each side (1.0: the range
        extended by its own width up and down; see :class:`~sb3_uduc.model_env.PredictionBounds`). The rows
        cut are logged as ``model/rollout_out_of_range``. It is a guard against absurd predictions (a reward
        of 1e38 would make the critic loss inf), not a regularizer. ``None``: only non-finite rows are cut
    :param termination_fn: ``"auto"`` (the task's, from :func:`sb3_uduc.envs.termination_fn`; walker and
        humanoid never terminate), ``None`` (never) or ``fn(next_obs) -> bool[N]``
    :param model_kwargs: extra keyword arguments of :class:`~sb3_uduc.dynamics.ProbabilisticEnsemble`
    :param trainer_kwargs: extra keyword arguments of :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer`
        (e.g. ``patience``, ``holdout_ratio``, ``num_elites``, ``target_update``, ``max_grad_norm``)
    :param ent_coef_lr: learning rate of the entropy temperature (Table 4: 3e-3 walker); ``None``: SB3's
        behaviour (``learning_rate``)
    :param fast_update: run SAC's gradient steps with :func:`sb3_uduc.fast_sac.fast_sac_train` (the same update
        as SB3's ``SAC.train()``, with hand-written gradients; several times fewer ops per step), falling back to
        SB3's own ``train()`` with a warning where it does not apply (e.g. ``use_sde``); ``False``: always SB3's
    :param n_threads: torch intra-op threads during :meth:`learn`, restored afterwards: ``"auto"`` (default: 1 on
        a CPU device, unchanged on a GPU), an int, or ``None`` (leave torch's setting); see :mod:`sb3_uduc.cpu`
    :param n_timesteps: default ``total_timesteps`` of :meth:`learn` (set from the zoo config)
    :param zoo_variant: ``"auto"`` (default; see above), ``None`` (never use zoo defaults), or an entry
        variant (``"paper"``, ``"cpu"``) whose values become the defaults
    :param zoo_conf: zoo YAML file to read instead of the bundled one
    :param kwargs: any :class:`~stable_baselines3.SAC` keyword argument (``learning_rate``, ``buffer_size``,
        ``learning_starts``, ``batch_size``, ``gradient_steps``, ``policy_kwargs``, ``seed``, ...)
    """

    policy_aliases: ClassVar = SAC.policy_aliases

    ensemble: Any
    trainer: Any
    env_id: str | None
    # model options (see the class docstring); set from MODEL_DEFAULTS / kwargs in __init__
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
    ent_coef_lr: float | None
    fast_update: bool
    n_threads: int | str | None
    n_timesteps: int | None
    synthetic_buffer: ModelReplayBuffer | None
    model_env: ModelEnv | None

    def __init__(self, policy: Any = "MlpPolicy", env: GymEnv | str | None = None, **kwargs: Any) -> None:
        from sb3_uduc.hyperparams import validate_hyperparams

        kwargs = validate_hyperparams(kwargs, "SACWithModel keyword argument")
        init_setup_model = bool(kwargs.pop("_init_setup_model", True))
        if env is None and _is_env_like(policy, self.policy_aliases):
            policy, env = "MlpPolicy", policy
        if env is None and init_setup_model:
            raise ValueError(
                "SACWithModel needs an environment: SACWithModel(env) or SACWithModel(policy, env)"
            )
        zoo_variant = kwargs.pop("zoo_variant", "auto")
        zoo_conf = kwargs.pop("zoo_conf", None)
        self.check_kwargs(kwargs)

        env_id = _env_id_of(env) if env is not None else None
        zoo = self._zoo_defaults(env_id, kwargs, zoo_variant, zoo_conf) if init_setup_model else {}
        zoo_policy = zoo.pop("policy", None)
        if zoo_policy is not None and policy == "MlpPolicy":
            policy = zoo_policy
        #: the zoo entry that supplied the defaults (``None``: none); ``learn()`` then shows a progress bar
        self.zoo_entry: str | None = None
        if zoo:
            from sb3_uduc.config import config_key

            self.zoo_entry = config_key(env_id or "", None if zoo_variant == "auto" else zoo_variant)
        params: dict[str, Any] = {**MODEL_DEFAULTS, **zoo, **kwargs}
        model_params = {k: params.pop(k) for k in MODEL_DEFAULTS}

        if isinstance(env, str):
            env = _make_env(env)
        super().__init__(policy, env, _init_setup_model=False, **params)  # type: ignore[arg-type]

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
        #: cumulative wall time (s) of model training, model rollouts and SAC updates
        self.timings: dict[str, float] = {"model_train_s": 0.0, "rollout_s": 0.0, "sac_train_s": 0.0}
        self._saved_rng_state: dict[str, Any] | None = None
        self._obs_groups: dict[str, tuple[int, int]] | None = None
        if init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ options
    @classmethod
    def valid_kwargs(cls) -> list[str]:
        """Every keyword argument the constructor accepts (SAC's, the model options, ``zoo_*``).

        :return: sorted names
        """
        return sorted({*_sac_kwarg_names(), *MODEL_DEFAULTS, *_ZOO_OPTIONS})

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
                f"SACWithModel got unknown option(s) {describe_unknown(unknown, valid)}; "
                f"valid options: {', '.join(valid)}"
            )

    @staticmethod
    def _zoo_defaults(
        env_id: str | None, kwargs: Mapping[str, Any], variant: str | None, conf: str | pathlib.Path | None
    ) -> dict[str, Any]:
        from sb3_uduc.config import ZooEntryNotFoundError, load_zoo_config

        if variant is None or env_id is None:
            if variant not in (None, "auto") and env_id is None:
                raise ValueError(f"zoo_variant={variant!r} needs an env with an ID (env.spec.id)")
            return {}
        if variant == "auto":
            if set(kwargs) - _NEUTRAL_KWARGS:
                return {}
            try:
                return load_zoo_config(env_id, conf=conf, variant=None)
            except (ZooEntryNotFoundError, FileNotFoundError):
                return {}
        return load_zoo_config(env_id, conf=conf, variant=variant)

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
        if self.ent_coef_lr is not None and self.ent_coef_optimizer is not None:
            update_learning_rate(self.ent_coef_optimizer, float(self.ent_coef_lr))
        obs_space, act_space = self.observation_space, self.action_space
        if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
            raise ValueError(f"SACWithModel needs a flat Box observation space, got {obs_space}")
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
        if self._saved_rng_state is not None:  # after load(): trainer counters and random generators
            state, self._saved_rng_state = self._saved_rng_state, None
            self.trainer.num_updates = int(state["num_updates"])
            self.trainer.num_rounds = int(state["num_rounds"])
            self.trainer.generator.set_state(state["trainer_generator"])
            assert self.model_env is not None
            self.model_env.generator.set_state(state["rollout_generator"])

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
                "SACWithModel: the env has no ID; model rollouts never terminate", UserWarning, stacklevel=3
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

    def _policy_fn(self) -> Callable[[th.Tensor], th.Tensor]:
        policy = self.policy
        vec_norm = self._vec_normalize_env

        def act(obs: th.Tensor) -> th.Tensor:
            if vec_norm is not None:
                obs = th.as_tensor(vec_norm.normalize_obs(obs.cpu().numpy()), device=self.device)
            if len(obs) <= _POLICY_CHUNK_ROWS:
                return policy._predict(obs, deterministic=False)
            # Chunked: the hidden activations of 100k rows (100 MB per layer) do not fit in cache; measured
            # on 2 CPU cores, a 2x256 actor on 100k rows takes 0.34-0.72 s in one call, 0.19-0.22 s in chunks.
            return th.cat(
                [policy._predict(chunk, deterministic=False) for chunk in obs.split(_POLICY_CHUNK_ROWS)]
            )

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

    # ------------------------------------------------------------------ SAC hooks
    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's own ``train()``, sampling mixed real/synthetic batches (``real_ratio`` real).

        :param gradient_steps: number of gradient steps
        :param batch_size: SAC batch size
        """
        real = self.replay_buffer
        assert real is not None and self.synthetic_buffer is not None
        self.replay_buffer = MixedReplaySampler(real, self.synthetic_buffer, float(self.real_ratio))  # type: ignore[assignment]
        t0 = time.perf_counter()
        try:
            if use_fast_update(self):
                fast_sac_train(self, gradient_steps, batch_size)
            else:
                super().train(gradient_steps, batch_size)
        finally:
            self.replay_buffer = real
        self.timings["sac_train_s"] += time.perf_counter() - t0
        self.logger.record("time/sac_train_s", self.timings["sac_train_s"])
        self.logger.record("time/model_train_s", self.timings["model_train_s"])
        self.logger.record("time/model_rollout_s", self.timings["rollout_s"])

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        super()._update_learning_rate(optimizers)
        if self.ent_coef_lr is not None and self.ent_coef_optimizer is not None:
            update_learning_rate(self.ent_coef_optimizer, float(self.ent_coef_lr))

    def learn(  # type: ignore[override]
        self: SelfSACWithModel,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "SACWithModel",
        reset_num_timesteps: bool = True,
        progress_bar: bool | None = None,
    ) -> SelfSACWithModel:
        """Train: SB3's loop plus the :class:`~sb3_uduc.callbacks.ModelRolloutCallback`.

        On a CPU device it runs with ``n_threads`` torch threads (default 1) and, before the first env step,
        warns once when the run's SAC updates are estimated (from a quick measurement) to take more than an
        hour (:func:`sb3_uduc.cpu.slow_run_warning`), naming the CPU-sized zoo entry.

        :param total_timesteps: env steps (``None``: ``n_timesteps`` from the zoo config)
        :param callback: callback(s) of the user (a callback, a list, a function or ``None``)
        :param log_interval: log every ``log_interval`` episodes
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: reset the step counter (SB3's meaning)
        :param progress_bar: show SB3's progress bar (tqdm + rich); ``None`` (default): shown for a model
            configured from a zoo entry (:attr:`zoo_entry`), not otherwise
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
            return super().learn(
                total_timesteps=int(total_timesteps),
                callback=CallbackList(callbacks),
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )

    def _cpu_entry_call(self) -> str | None:
        """``SACWithModel("<id>", zoo_variant="cpu")`` when the bundled zoo file has a CPU entry for the env."""
        if self.env_id is None or (self.zoo_entry or "").endswith("@cpu"):
            return None
        from sb3_uduc.config import ZooEntryNotFoundError, raw_zoo_entry

        try:
            raw_zoo_entry(self.env_id, variant="cpu")
        except (ZooEntryNotFoundError, FileNotFoundError, ValueError):
            return None
        return f'SACWithModel("{self.env_id}", zoo_variant="cpu") (or --variant cpu on the command line)'

    # ------------------------------------------------------------------ synthetic buffer
    def save_synthetic_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Save the synthetic (model) buffer as a pickle, like SB3's ``save_replay_buffer`` does the real one.

        :param path: file path (``.pkl`` added when it has no suffix) or file-like object
        """
        assert self.synthetic_buffer is not None, "the model has no synthetic buffer"
        save_to_pkl(path, self.synthetic_buffer, self.verbose)

    def load_synthetic_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Load a synthetic buffer saved with :meth:`save_synthetic_buffer` (or beside a replay buffer).

        :param path: file path or file-like object
        :raises TypeError: when the file does not hold a :class:`~sb3_uduc.buffers.ModelReplayBuffer`
        """
        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, ModelReplayBuffer):
            raise TypeError(
                f"{path} does not hold a synthetic buffer (ModelReplayBuffer) but a {type(buffer).__name__}; "
                "a real replay buffer is loaded with load_replay_buffer()"
            )
        buffer.device = self.device
        self.synthetic_buffer = buffer

    def save_replay_buffer(
        self, path: str | pathlib.Path | io.BufferedIOBase, synthetic: bool = True
    ) -> None:
        """Save the REAL replay buffer (exactly SB3's file) and, beside it, the synthetic buffer.

        With a path, the synthetic buffer goes to :func:`synthetic_buffer_path` (``rb.pkl`` ->
        ``rb_synthetic.pkl``), so SB3's ``CheckpointCallback(save_replay_buffer=True)`` carries both and a
        resumed run trains on the same mixed batches instead of 100 % real data until the next model update.

        :param path: file path or file-like object (a file-like object gets the real buffer only; use
            :meth:`save_synthetic_buffer` for the other)
        :param synthetic: also save the synthetic buffer (when there is one)
        """
        super().save_replay_buffer(path)
        if synthetic and self.synthetic_buffer is not None and isinstance(path, (str, pathlib.Path)):
            self.save_synthetic_buffer(synthetic_buffer_path(path))

    def load_replay_buffer(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        truncate_last_traj: bool = True,
        synthetic: bool = True,
    ) -> None:
        """Load the real replay buffer (SB3's method) and, when a file sits beside it, the synthetic buffer.

        :param path: file path or file-like object of the real buffer
        :param truncate_last_traj: SB3's meaning (only for ``HerReplayBuffer``)
        :param synthetic: also load :func:`synthetic_buffer_path` when that file exists
        """
        if isinstance(path, (str, pathlib.Path)):
            given = pathlib.Path(path)
            if not given.exists() and not given.with_suffix(".pkl").exists():
                raise FileNotFoundError(f"replay buffer file not found: {path}")
        super().load_replay_buffer(path, truncate_last_traj=truncate_last_traj)
        if synthetic and isinstance(path, (str, pathlib.Path)):
            sibling = synthetic_buffer_path(path)
            if sibling.exists():
                self.load_synthetic_buffer(sibling)

    # ------------------------------------------------------------------ save / load
    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "ensemble",
            "trainer",
            "synthetic_buffer",
            "model_env",
            "_obs_groups",
            "_fast_update_warned",
            "_slow_run_warned",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "ensemble", "trainer.optimizer"], variables

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save policy, critics, ensemble (with targets, normalizer, log-variance bounds), model optimizer and
        the trainer's counters and random state. The synthetic buffer is not saved (regenerated at the next
        model update); the real one is saved separately with :meth:`save_replay_buffer`.

        :param path: zip file path or file-like object
        :param exclude: extra attribute names not to save
        :param include: attribute names to save although excluded by default
        """
        assert self.trainer is not None and self.model_env is not None
        self._saved_rng_state = {
            "num_updates": self.trainer.num_updates,
            "num_rounds": self.trainer.num_rounds,
            "trainer_generator": self.trainer.generator.get_state(),
            "rollout_generator": self.model_env.generator.get_state(),
        }
        try:
            super().save(path, exclude=exclude, include=include)
        finally:
            self._saved_rng_state = None

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfSACWithModel],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | str | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfSACWithModel:
        """Load a saved model; ``env`` may also be an env ID (e.g. a perturbed ``UDUC/...`` task).

        :param path: zip file path or file-like object
        :param env: env ID, env or VecEnv to attach (``None``: none; enough for ``predict``)
        :param device: torch device
        :param custom_objects: objects replacing saved ones (SB3's meaning)
        :param print_system_info: print the saved and current system info
        :param force_reset: reset the env before further training
        :param kwargs: attributes to change on the loaded model
        :return: the model
        """
        _check_saved_zip(path)
        env_id = _env_id_of(env) if env is not None else None
        if isinstance(env, str):
            env = _make_env(env)
        model = super().load(
            path,
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
        if env_id is not None and env_id != model.env_id:
            model.env_id = env_id
            state = model.model_env.generator.get_state() if model.model_env is not None else None
            model._build_model_env()
            if state is not None and model.model_env is not None:
                model.model_env.generator.set_state(state)
        return model
