"""The one definition of the model options: :class:`ModelOptions` (name, type, default, check and description
of each) and the few learner-specific options (:data:`LEARNER_OPTIONS`).

Everything else reads them: the learners' signatures and docstrings (:mod:`sb3_uduc.model_based.options`), the
hyperparameter schema (:data:`sb3_uduc.hyperparams.HYPERPARAMETERS`), the zoo YAML loader and the CLIs (through
the schema) and the options table of ``docs/learners.md`` (:func:`options_markdown`, compared by a test).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from sb3_uduc.hyperparams.conversion import Reject
from sb3_uduc.hyperparams.option_checks import (
    check_model_hidden,
    check_model_loss,
    check_n_threads,
    check_reg_coef,
    check_rollout_schedule,
    check_termination_fn,
)
from sb3_uduc.hyperparams.problems import HyperparameterError, Problem
from sb3_uduc.hyperparams.spec import (
    HyperparameterSpec,
    bool_spec,
    float_spec,
    int_spec,
    mapping_spec,
    option_spec,
)

__all__ = [
    "LEARNER_OPTIONS",
    "LEARNER_OPTION_SPECS",
    "MODEL_OPTION_SPECS",
    "LearnerOption",
    "ModelOptions",
    "check_model_options",
    "model_option_defaults",
    "model_option_docs",
    "options_markdown",
]

_POSITIVE_INT = int_spec(1)
#: The options that are sequences: kept as tuples, so that equal options compare equal.
_SEQUENCES = ("model_hidden", "rollout_schedule")


def _option(default: Any, spec: HyperparameterSpec, doc: str) -> Any:
    """A :class:`ModelOptions` field: its default, what it accepts and its ``:param:`` text (reST)."""
    return field(default=default, metadata={"spec": spec, "doc": doc})


@dataclass(frozen=True, kw_only=True)
class ModelOptions:
    """The options model-based training adds to an SB3 learner (defaults: Table 4 of the paper where it gives a
    value), checked on construction.

    Pass them flat (``SACWithModel(env, model_loss="nll")``, the zoo YAML's and ``--hyperparams``' form) or at
    once (``SACWithModel(env, model_options=ModelOptions(model_loss="nll"))``, or a dict of some of them, the way
    SB3 takes ``policy_kwargs``). ``model.model_options`` gives a learner's complete set.

    :raises HyperparameterError: (a ``ValueError``) naming every invalid option, its value and what it accepts
    """

    model_loss: str = _option(
        "uduc",
        option_spec("a model loss name", check_model_loss),
        'ensemble loss: ``"nll"`` (plain MBPO), ``"l2"``, ``"fdiv"`` or ``"uduc"``',
    )
    ensemble_size: int = _option(5, _POSITIVE_INT, "number of members ``B`` (Table 4: 5, humanoid 7)")
    model_hidden: Sequence[int] = _option(
        (200, 200, 200, 200),
        option_spec("a list of positive integers (hidden layer widths, e.g. [200, 200])", check_model_hidden),
        "hidden layer widths of each member (Table 4: 4 x 200)",
    )
    model_lr: float = _option(
        3e-4, float_spec(0.0, lo_open=True), "Adam learning rate of the ensemble (3e-4)"
    )
    model_batch_size: int = _option(256, _POSITIVE_INT, "rows per member per model gradient step (256)")
    model_train_freq: int = _option(250, _POSITIVE_INT, "env steps between model updates ``F_model`` (250)")
    model_max_epochs: int | None = _option(
        None,
        int_spec(1, none=True, none_means="holdout early stopping only"),
        "cap on epochs per model fit (``None``: holdout early stopping only)",
    )
    model_max_steps: int | None = _option(
        None,
        int_spec(1, none=True, none_means="no cap"),
        "cap on gradient steps per model fit (``None``: no cap); the CPU-sized configs use it to bound the time "
        "per model update (the model is warm-started, so training accumulates)",
    )
    rollouts_per_step: int = _option(
        400,
        _POSITIVE_INT,
        "model rollouts started per env step; each update starts ``rollouts_per_step * model_train_freq`` "
        "rollouts (Table 4: 400 -> 100k)",
    )
    rollout_schedule: Sequence[float] = _option(
        (20, 150, 1, 1),
        option_spec(
            "4 numbers [epoch_a, epoch_b, len_a, len_b] with epoch_a <= epoch_b and lengths >= 1",
            check_rollout_schedule,
        ),
        "``[epoch_a, epoch_b, len_a, len_b]`` rollout length, linear in the epoch (Table 4: ``[20, 150, 1, 1]``, "
        "humanoid ``[20, 300, 1, 25]``)",
    )
    epoch_length: int = _option(
        1000,
        _POSITIVE_INT,
        "env steps per epoch of the rollout schedule and of ``retain_epochs`` (1000, the episode length)",
    )
    real_ratio: float = _option(
        0.05,
        float_spec(0.0, 1.0),
        "fraction of each batch of the learner's update drawn from the real buffer (MBPO: 0.05)",
    )
    retain_epochs: float = _option(
        1,
        float_spec(0.0, lo_open=True),
        "epochs of synthetic data kept (Table 4: 1, humanoid 5); the model buffer holds "
        "``retain_epochs * epoch_length * rollouts_per_step * rollout_length`` transitions",
    )
    synthetic_buffer_size: int | None = _option(
        None,
        int_spec(1, none=True, none_means="the retain_epochs rule"),
        "fixed capacity of the model buffer, overriding the ``retain_epochs`` rule",
    )
    reg_coef: float | Mapping[str, float] | None = _option(
        None,
        option_spec(
            "a number >= 0 or a mapping {model loss name: number >= 0}",
            check_reg_coef,
            none=True,
            none_means="Table 5",
        ),
        "regularization coefficient of the loss, or a mapping ``{loss: coef}`` (the zoo configs hold Table 5 "
        "this way); ``None``: Table 5 for the task (fallback: the walker_walk row)",
    )
    uduc_tau: float = _option(1.0, float_spec(0.0, lo_open=True), "UDUC temperature ``tau``")
    target_rho: float | None = _option(
        None,
        float_spec(0.0, 1.0, none=True, none_means="the trainer's default"),
        "Polyak rate ``rho`` of the ensemble's target networks (``None``: the trainer's default)",
    )
    self_regularization: bool = _option(
        True, bool_spec(), "include each member's own target sample in its UDUC contrast set"
    )
    rollout_use_target: bool = _option(
        True, bool_spec(), "roll out with the target parameters ``theta_bar`` (Algorithm 1, line 10)"
    )
    rollout_deterministic: bool = _option(
        False, bool_spec(), "roll out with the predicted mean instead of sampling"
    )
    rollout_bound_margin: float | None = _option(
        1.0,
        float_spec(0.0, none=True, none_means="cut only non-finite predictions"),
        "cut model predictions (next observation or reward) outside the range of the real data seen so far, "
        "widened by this fraction of its width on each side (1.0: the range extended by its own width up and "
        "down; see :class:`~sb3_uduc.model_env.PredictionBounds`). The rows cut are logged as "
        "``model/rollout_out_of_range``. It is a guard against absurd predictions (a reward of 1e38 would make "
        "the critic loss inf), not a regularizer. ``None``: only non-finite rows are cut",
    )
    termination_fn: str | Callable[[Any], Any] | None = _option(  # noqa: RUF009 -- a field(), not a shared value
        "auto",
        option_spec("'auto' or a callable fn(next_obs) -> bool[N]", check_termination_fn, none=True),
        '``"auto"`` (the task\'s, from :func:`sb3_uduc.envs.termination_fn`; walker and humanoid never '
        "terminate), ``None`` (never) or ``fn(next_obs) -> bool[N]``",
    )
    model_kwargs: Mapping[str, Any] | None = _option(
        None, mapping_spec(), "extra keyword arguments of :class:`~sb3_uduc.dynamics.ProbabilisticEnsemble`"
    )
    trainer_kwargs: Mapping[str, Any] | None = _option(
        None,
        mapping_spec(),
        "extra keyword arguments of :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer` (e.g. ``patience``, "
        "``holdout_ratio``, ``num_elites``, ``target_update``, ``max_grad_norm``); its loss options "
        "(``nll_reduction``, ``fdiv_squash``, ...) go into the loss object with the ones above, and a loss "
        "object as ``loss`` (:class:`~sb3_uduc.dynamics.losses.UDUC`, ...) replaces them",
    )
    n_threads: int | str | None = _option(
        "auto",
        option_spec("'auto' or an integer >= 1", check_n_threads, none=True, none_means="leave torch's"),
        'torch intra-op threads during ``learn()``, restored afterwards: ``"auto"`` (default: 1 on a CPU '
        "device, unchanged on a GPU), an int, or ``None`` (leave torch's setting); see :mod:`sb3_uduc.cpu`",
    )
    n_timesteps: int | None = _option(
        None,
        int_spec(1, none=True, none_means="the zoo entry's / learn()'s default"),
        "default ``total_timesteps`` of ``learn()`` (set from the zoo config)",
    )

    def __post_init__(self) -> None:
        problems: list[Problem] = []
        for f in dataclasses.fields(self):
            spec: HyperparameterSpec = f.metadata["spec"]
            value = getattr(self, f.name)
            try:
                checked = spec.check(value, True)
                if f.name in _SEQUENCES:  # one form whatever the source (a YAML or JSON list, a tuple)
                    checked = tuple(checked)
                object.__setattr__(self, f.name, checked)
            except Reject as rej:
                problems.append(Problem(f.name, value, spec.expected, rej.detail))
        if not problems and isinstance(self.reg_coef, Mapping) and self.model_loss not in self.reg_coef:
            problems.append(
                Problem(
                    "reg_coef",
                    self.reg_coef,
                    f"a mapping with an entry for model_loss={self.model_loss!r}",
                    f"it has: {', '.join(self.reg_coef)}",
                )
            )
        if problems:
            raise HyperparameterError(problems, "ModelOptions")

    def to_dict(self) -> dict[str, Any]:
        """The options as flat keyword arguments (what a zoo YAML entry or ``--hyperparams`` holds).

        :return: ``{option: value}`` in definition order
        """
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def replace(self, **changes: Any) -> ModelOptions:
        """A copy with some options changed (checked again).

        :param changes: options by name
        :return: the new options
        :raises TypeError: for a name that is not a model option
        """
        return dataclasses.replace(self, **changes)


class LearnerOption(NamedTuple):
    """An option that only some model-based learners take (each declares it in its own signature).

    :param default: the default
    :param spec: what it accepts
    :param doc: its ``:param:`` text (reST)
    """

    default: Any
    spec: HyperparameterSpec
    doc: str


#: The learner-specific options: SAC's, TQC's and CrossQ's temperature learning rate, SAC's fast update, actor
#: update interval and resets, TD3's exploration noise. FastSAC takes the SAC ones too.
LEARNER_OPTIONS: dict[str, LearnerOption] = {
    "ent_coef_lr": LearnerOption(
        None,
        float_spec(0.0, lo_open=True, none=True, none_means="use learning_rate"),
        "learning rate of the entropy temperature (Table 4: 3e-3 walker); ``None``: SB3's behaviour "
        "(``learning_rate``)",
    ),
    "fast_update": LearnerOption(
        True,
        bool_spec(),
        "run SAC's gradient steps with :func:`sb3_uduc.fast_sac.fast_sac_train` (the same update as SB3's "
        "``SAC.train()``, with hand-written gradients; several times fewer ops per step), falling back to SB3's "
        "own ``train()`` with a warning where it does not apply (e.g. ``use_sde``); ``False``: always SB3's",
    ),
    "exploration_noise": LearnerOption(
        0.1,
        float_spec(0.0, none=True, none_means="no exploration noise"),
        "standard deviation of the Gaussian exploration noise in the scaled action space ``[-1, 1]`` (TD3 "
        "paper: 0.1), added to the actor's actions in the env (as SB3's ``NormalActionNoise``, used when "
        "``action_noise`` is ``None``) and in the model rollouts; ``None`` or 0: none (SB3's TD3 default "
        "explores only through ``action_noise``)",
    ),
    "actor_update_interval": LearnerOption(
        1,
        _POSITIVE_INT,
        "update the actor and the entropy temperature on every k-th SAC gradient step only (counted over the "
        'run; the critics every step): Table 4\'s "actor update frequency" (4 for walker) in the semantics of '
        "pytorch_sac. Needs the fast update (``fast_update=True`` and a supported policy)",
    ),
    "reset_interval": LearnerOption(
        None,
        int_spec(1, none=True, none_means="never"),
        "env steps between resets of the SAC networks (fresh actor, critics and targets, Adam states and "
        "temperature; buffers and model kept): the primacy-bias remedy of SR-SAC; ``None``: never",
    ),
}

#: What each model option accepts (the schema's entries for them).
MODEL_OPTION_SPECS: dict[str, HyperparameterSpec] = {
    f.name: f.metadata["spec"] for f in dataclasses.fields(ModelOptions)
}
#: What each learner-specific option accepts.
LEARNER_OPTION_SPECS: dict[str, HyperparameterSpec] = {k: o.spec for k, o in LEARNER_OPTIONS.items()}


def check_model_options(value: Any, convert: bool) -> Any:
    """A :class:`ModelOptions`, or a mapping of some model options (each checked).

    :param value: the value given
    :param convert: accept values that need a conversion (numeric strings, lists for tuples)
    :return: the (converted) value
    :raises Reject: when the value does not fit
    """
    if isinstance(value, ModelOptions):
        return value
    if not isinstance(value, Mapping):
        raise Reject()
    unknown = [k for k in value if k not in MODEL_OPTION_SPECS]
    if unknown:
        raise Reject(f"not model options: {', '.join(map(repr, unknown))}")
    out = {}
    for key, item in value.items():
        try:
            out[key] = MODEL_OPTION_SPECS[key].check(item, convert)
        except Reject as rej:
            raise Reject(f"{key}={item!r}: expected {MODEL_OPTION_SPECS[key].expected}") from rej
    return out


def model_option_defaults() -> dict[str, Any]:
    """The model options' defaults, in definition order.

    :return: ``{option: default}``
    """
    return {f.name: f.default for f in dataclasses.fields(ModelOptions)}


def model_option_docs() -> dict[str, str]:
    """The ``:param:`` text of every model option and learner-specific option.

    :return: ``{option: reST text}``
    """
    docs = {f.name: f.metadata["doc"] for f in dataclasses.fields(ModelOptions)}
    docs.update((k, o.doc) for k, o in LEARNER_OPTIONS.items())
    return docs


def _markdown(text: str) -> str:
    text = re.sub(r":\w+:`~?([\w.]+)`", lambda m: "`" + m.group(1).rsplit(".", 1)[-1] + "`", text)
    return text.replace("``", "`").replace("|", "\\|")


def _default_text(value: Any) -> str:
    if isinstance(value, tuple):
        value = list(value)
    if isinstance(value, str):
        return f'`"{value}"`'
    return f"`{value}`" if isinstance(value, list) else f"{value}"


def options_markdown() -> str:
    """The options table of ``docs/learners.md``, made from the definitions (a test compares the two).

    :return: a markdown table: option, default, meaning
    """
    rows = ["| option | default | meaning |", "| --- | --- | --- |"]
    defaults = {**model_option_defaults(), **{k: o.default for k, o in LEARNER_OPTIONS.items()}}
    for name, doc in model_option_docs().items():
        rows.append(f"| `{name}` | {_default_text(defaults[name])} | {_markdown(doc)} |")
    return "\n".join(rows)
