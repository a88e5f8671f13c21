"""The model options of every ``XWithModel`` learner: defaults, their one description, and argument handling.

* :data:`COMMON_MODEL_DEFAULTS`: the options every model-based learner takes (dynamics ensemble, trainer,
  rollouts, mixed sampling, threads); each learner adds its own few (:data:`LEARNER_OPTION_DEFAULTS`);
* :data:`MODEL_OPTION_DOCS`: the ``:param:`` text of each option -- the ONE place they are described; the
  learners' docstrings are composed from it (:func:`compose_docstring`), so ``help(TD3WithModel)`` lists them;
* :func:`records_passed_arguments`: the constructors have explicit keyword arguments (IDEs, ``help()`` and
  ``inspect.signature`` show them); this decorator records which ones the caller actually passed, because
  the zoo-config defaults apply only when nothing but :data:`NEUTRAL_KWARGS` was passed;
* :class:`UnknownOptionError`: the constructors also take ``**kwargs`` so that a misspelt option gets one
  error with a suggestion (``'model_los' (did you mean 'model_loss'?)``) instead of Python's bare ``TypeError``.
"""

from __future__ import annotations

import functools
import inspect
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

__all__ = [
    "COMMON_MODEL_DEFAULTS",
    "LEARNER_OPTION_DEFAULTS",
    "MODEL_OPTION_DOCS",
    "NEUTRAL_KWARGS",
    "ZOO_OPTIONS",
    "UnknownOptionError",
    "compose_docstring",
    "declared_signature",
    "learner_model_defaults",
    "records_passed_arguments",
]


class UnknownOptionError(TypeError, ValueError):
    """An unknown keyword argument (the message lists the valid ones); both a ``TypeError`` and a ``ValueError``."""


#: Model-side keyword arguments every model-based learner takes, and their defaults (Table 4 of the paper where
#: it gives a value). The learner-specific ones (``ent_coef_lr``, ``fast_update``, ``exploration_noise``) are in
#: :data:`LEARNER_OPTION_DEFAULTS`.
COMMON_MODEL_DEFAULTS: dict[str, Any] = {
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
    "n_threads": "auto",
    "n_timesteps": None,
}

#: Options only some learners take: the entropy temperature's learning rate (SAC, TQC, CrossQ), the fast SAC
#: update and the actor's update interval (SAC) and TD3's exploration noise.
LEARNER_OPTION_DEFAULTS: dict[str, Any] = {
    "ent_coef_lr": None,
    "fast_update": True,
    "exploration_noise": 0.1,
    "actor_update_interval": 1,
    "reset_interval": None,
}

#: Keyword arguments that do not change the algorithm: passing only these still applies zoo defaults.
NEUTRAL_KWARGS = frozenset({"verbose", "seed", "device", "tensorboard_log", "stats_window_size"})

#: Options that select the zoo-config defaults (not stored as hyperparameters).
ZOO_OPTIONS = ("zoo_variant", "zoo_conf")

#: The description of every model option (``:param:`` text, reST); :func:`compose_docstring` puts them into
#: each learner's docstring.
MODEL_OPTION_DOCS: dict[str, str] = {
    "model_loss": 'ensemble loss: ``"nll"`` (plain MBPO), ``"l2"``, ``"fdiv"`` or ``"uduc"``',
    "ensemble_size": "number of members ``B`` (Table 4: 5, humanoid 7)",
    "model_hidden": "hidden layer widths of each member (Table 4: 4 x 200)",
    "model_lr": "Adam learning rate of the ensemble (3e-4)",
    "model_batch_size": "rows per member per model gradient step (256)",
    "model_train_freq": "env steps between model updates ``F_model`` (250)",
    "model_max_epochs": "cap on epochs per model fit (``None``: holdout early stopping only)",
    "model_max_steps": "cap on gradient steps per model fit (``None``: no cap); the CPU-sized configs use it to "
    "bound the time per model update (the model is warm-started, so training accumulates)",
    "rollouts_per_step": "model rollouts started per env step; each update starts "
    "``rollouts_per_step * model_train_freq`` rollouts (Table 4: 400 -> 100k)",
    "rollout_schedule": "``[epoch_a, epoch_b, len_a, len_b]`` rollout length, linear in the epoch (Table 4: "
    "``[20, 150, 1, 1]``, humanoid ``[20, 300, 1, 25]``)",
    "epoch_length": "env steps per epoch of the rollout schedule and of ``retain_epochs`` (1000, the episode "
    "length)",
    "real_ratio": "fraction of each batch of the learner's update drawn from the real buffer (MBPO: 0.05)",
    "retain_epochs": "epochs of synthetic data kept (Table 4: 1, humanoid 5); the model buffer holds "
    "``retain_epochs * epoch_length * rollouts_per_step * rollout_length`` transitions",
    "synthetic_buffer_size": "fixed capacity of the model buffer, overriding the ``retain_epochs`` rule",
    "reg_coef": "regularization coefficient of the loss, or a mapping ``{loss: coef}`` (the zoo configs hold "
    "Table 5 this way); ``None``: Table 5 for the task (fallback: the walker_walk row)",
    "uduc_tau": "UDUC temperature ``tau``",
    "target_rho": "Polyak rate ``rho`` of the ensemble's target networks (``None``: the trainer's default)",
    "self_regularization": "include each member's own target sample in its UDUC contrast set",
    "rollout_use_target": "roll out with the target parameters ``theta_bar`` (Algorithm 1, line 10)",
    "rollout_deterministic": "roll out with the predicted mean instead of sampling",
    "rollout_bound_margin": "cut model predictions (next observation or reward) outside the range of the real "
    "data seen so far, widened by this fraction of its width on each side (1.0: the range extended by its own "
    "width up and down; see :class:`~sb3_uduc.model_env.PredictionBounds`). The rows cut are logged as "
    "``model/rollout_out_of_range``. It is a guard against absurd predictions (a reward of 1e38 would make the "
    "critic loss inf), not a regularizer. ``None``: only non-finite rows are cut",
    "termination_fn": '``"auto"`` (the task\'s, from :func:`sb3_uduc.envs.termination_fn`; walker and humanoid '
    "never terminate), ``None`` (never) or ``fn(next_obs) -> bool[N]``",
    "model_kwargs": "extra keyword arguments of :class:`~sb3_uduc.dynamics.ProbabilisticEnsemble`",
    "trainer_kwargs": "extra keyword arguments of :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer` (e.g. "
    "``patience``, ``holdout_ratio``, ``num_elites``, ``target_update``, ``max_grad_norm``); its loss options "
    "(``nll_reduction``, ``fdiv_squash``, ...) go into the loss object with the ones above, and a loss object as "
    "``loss`` (:class:`~sb3_uduc.dynamics.losses.UDUC`, ...) replaces them",
    "ent_coef_lr": "learning rate of the entropy temperature (Table 4: 3e-3 walker); ``None``: SB3's behaviour "
    "(``learning_rate``)",
    "fast_update": "run SAC's gradient steps with :func:`sb3_uduc.fast_sac.fast_sac_train` (the same update as "
    "SB3's ``SAC.train()``, with hand-written gradients; several times fewer ops per step), falling back to "
    "SB3's own ``train()`` with a warning where it does not apply (e.g. ``use_sde``); ``False``: always SB3's",
    "actor_update_interval": "update the actor and the entropy temperature on every k-th SAC gradient step "
    'only (counted over the run; the critics every step): Table 4\'s "actor update frequency" (4 for walker) '
    "in the semantics of pytorch_sac. Needs the fast update (``fast_update=True`` and a supported policy)",
    "reset_interval": "env steps between resets of the SAC networks (fresh actor, critics and targets, Adam "
    "states and temperature; buffers and model kept): the primacy-bias remedy of SR-SAC; ``None``: never",
    "exploration_noise": "standard deviation of the Gaussian exploration noise in the scaled action space "
    "``[-1, 1]`` (TD3 paper: 0.1), added to the actor's actions in the env (as SB3's ``NormalActionNoise``, "
    "used when ``action_noise`` is ``None``) and in the model rollouts; ``None`` or 0: none (SB3's TD3 "
    "default explores only through ``action_noise``)",
    "n_threads": 'torch intra-op threads during ``learn()``, restored afterwards: ``"auto"`` (default: 1 on a CPU '
    "device, unchanged on a GPU), an int, or ``None`` (leave torch's setting); see :mod:`sb3_uduc.cpu`",
    "n_timesteps": "default ``total_timesteps`` of ``learn()`` (set from the zoo config)",
    "zoo_variant": '``"auto"`` (default: when nothing but ``verbose``/``seed``/``device``/``tensorboard_log``/'
    "``stats_window_size`` is passed and the env ID has an entry in the learner's bundled zoo config, that "
    'entry supplies the defaults), ``None`` (never use zoo defaults), or an entry variant (``"paper"``, '
    '``"cpu"``) whose values become the defaults (explicit arguments still override)',
    "zoo_conf": "zoo YAML file to read instead of the learner's bundled one",
    "kwargs": "nothing else: an unknown name raises :class:`~sb3_uduc.model_based.UnknownOptionError` naming "
    "the closest valid option",
}

_WRAP = 104


def learner_model_defaults(*extras: str) -> dict[str, Any]:
    """A learner's model options: :data:`COMMON_MODEL_DEFAULTS` with ``extras`` (from
    :data:`LEARNER_OPTION_DEFAULTS`) before ``n_threads``.

    :param extras: learner-specific option names
    :return: ``{option: default}`` in the learner's signature order
    """
    unknown = [e for e in extras if e not in LEARNER_OPTION_DEFAULTS]
    if unknown:
        raise ValueError(f"unknown learner option(s) {unknown}; valid: {', '.join(LEARNER_OPTION_DEFAULTS)}")
    common = list(COMMON_MODEL_DEFAULTS.items())
    cut = [k for k, _ in common].index("n_threads")
    return dict(common[:cut] + [(e, LEARNER_OPTION_DEFAULTS[e]) for e in extras] + common[cut:])


F = TypeVar("F", bound=Callable[..., None])


def records_passed_arguments(init: F) -> F:
    """Decorate an ``__init__`` so that it can tell which arguments its caller passed.

    During the call, ``self.__dict__["_passed_arguments"]`` holds the names passed (positionally, by keyword
    or through ``**kwargs``); it is removed afterwards, so it is never saved. When a subclass's decorated
    ``__init__`` calls this one, the outermost call's names count.

    :param init: the ``__init__`` to wrap (``inspect.signature`` and ``help()`` still show its signature)
    :return: the wrapped ``__init__``
    """
    signature = inspect.signature(init)
    var_keyword = next(
        (p.name for p in signature.parameters.values() if p.kind is inspect.Parameter.VAR_KEYWORD), None
    )

    @functools.wraps(init)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> None:
        outer = "_passed_arguments" not in self.__dict__
        if outer:
            arguments = signature.bind(self, *args, **kwargs).arguments
            names = set(arguments) - {next(iter(signature.parameters))}
            if var_keyword is not None:
                names.discard(var_keyword)
                names.update(arguments.get(var_keyword, {}))
            self.__dict__["_passed_arguments"] = frozenset(names)
        try:
            init(self, *args, **kwargs)
        finally:
            if outer:
                self.__dict__.pop("_passed_arguments", None)

    wrapper._records_passed_arguments = True  # type: ignore[attr-defined]
    return wrapper  # type: ignore[return-value]


def declared_signature(cls: type) -> inspect.Signature:
    """The signature of the nearest ``__init__`` in ``cls``'s MRO decorated with :func:`records_passed_arguments`.

    A subclass that forwards ``*args, **kwargs`` keeps its learner's options this way.

    :param cls: a model-based learner class (or a subclass)
    :return: the signature
    """
    for klass in cls.__mro__:
        init = vars(klass).get("__init__")
        if init is not None and getattr(init, "_records_passed_arguments", False):
            return inspect.signature(init)
    return inspect.signature(cls.__init__)  # type: ignore[misc]


def _param_lines(name: str, text: str, indent: str) -> list[str]:
    words = f":param {name}: {text}".split(" ")
    lines, line = [], indent
    for word in words:
        if len(line) + len(word) + 1 > _WRAP and line.strip():
            lines.append(line.rstrip())
            line = indent + "    "
        line += word + " "
    lines.append(line.rstrip())
    return lines


def base_param_docs(base: type) -> dict[str, str]:
    """The ``:param name: text`` entries of a class docstring (SB3's style), continuation lines joined.

    :param base: e.g. :class:`stable_baselines3.TD3`
    :return: ``{name: text}``
    """
    out: dict[str, str] = {}
    current: str | None = None
    for raw in inspect.cleandoc(base.__doc__ or "").splitlines():
        match = re.match(r":param (\w+):\s*(.*)", raw.strip())
        if match:
            current = match.group(1)
            out[current] = match.group(2)
        elif current is not None and raw.strip() and not raw.strip().startswith(":"):
            out[current] += " " + raw.strip()
        else:
            current = None
    return out


def compose_docstring(cls: type, base: type, base_names: Sequence[str], model_names: Sequence[str]) -> str:
    """``cls.__doc__`` with the ``:param:`` lines of every constructor argument appended, in signature order.

    The base algorithm's arguments are described by its own docstring (SB3 / sb3-contrib), the model options
    by :data:`MODEL_OPTION_DOCS`; a ``:param:`` line already in ``cls.__doc__`` is kept and not repeated.

    :param cls: the model-based learner
    :param base: the algorithm it extends
    :param base_names: the base algorithm's keyword arguments (without ``policy``/``env``)
    :param model_names: the model options, then ``zoo_variant``, ``zoo_conf``
    :return: the docstring
    """
    doc = inspect.cleandoc(cls.__doc__ or "")
    own = set(re.findall(r":param (\w+):", doc))
    base_docs = base_param_docs(base)
    lines = [doc, ""]
    for name in [*base_names, *model_names, "kwargs"]:
        if name in own:
            continue
        text = MODEL_OPTION_DOCS.get(name) or base_docs.get(name) or f"see :class:`{base.__qualname__}`"
        if name in base_names and name not in MODEL_OPTION_DOCS:
            text += f" ({base.__name__}'s argument)"
        lines.extend(_param_lines(name, text, ""))
    return "\n".join(lines)


def describe_valid(unknown: Sequence[str], valid: Sequence[str]) -> str:
    """``'lr' (did you mean 'model_lr'?)``: see :func:`sb3_uduc.config.describe_unknown`.

    :param unknown: the unknown names
    :param valid: the valid names
    :return: the description
    """
    from sb3_uduc.config import describe_unknown

    return describe_unknown(list(unknown), list(valid))


def passed_arguments(
    obj: Any, arguments: Mapping[str, Any], extra: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a constructor's ``locals()`` into what the caller passed and the signature defaults.

    :param obj: the instance being built (its ``_passed_arguments``, see :func:`records_passed_arguments`)
    :param arguments: ``locals()`` of the constructor
    :param extra: its ``**kwargs``
    :return: ``(passed, all)``: the passed arguments (``**kwargs`` included), and every named argument
    """
    named = {k: v for k, v in arguments.items() if k not in ("self", "kwargs", "__class__")}
    passed_names = obj.__dict__.get("_passed_arguments", frozenset(named))
    passed = {k: v for k, v in named.items() if k in passed_names}
    return {**passed, **extra}, named
