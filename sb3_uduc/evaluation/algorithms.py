"""Algorithm registry of the robustness sweep: name -> how to build, train, save and load it.

The paper's baselines (Section 4.1) are MBPO with four ways of training its ensemble -- ``nll`` (plain
MBPO), ``l2``, ``fdiv`` and ``uduc`` -- all built as :class:`sb3_uduc.sac_with_model.SACWithModel` with the
matching ``model_loss``. Two model-free references are built as :class:`sb3_uduc.fast_sac.FastSAC`
(Stable-Baselines3's SAC update, computed faster, plus the entry's ``ent_coef_lr``):

* ``sac`` ("SAC"): **1 gradient step per env step** -- what a user would pick instead of a model-based learner,
  and on the CPU entry no worse than SAC at the entry's update rate for a fraction of its cost (docs/sweep.md,
  "Algorithms");
* ``sac-utd`` ("SAC (matched UTD)"): the entry's ``gradient_steps``, i.e. the model-based learners' update
  rate, to tell the gain of the model apart from the gain of the extra updates.

Domain randomization (DR, :mod:`sb3_uduc.envs.randomized.dr_ranges`): ``sac-dr`` ("SAC+DR"), ``nll-dr`` ("MBPO+DR") and
``uduc-dr`` ("MBPO+UDUC+DR") are ``sac``, ``nll`` and ``uduc`` -- same class, fixed keyword arguments and zoo
entry -- trained on the randomized task ``make_env(<training env>, randomize=<the sweep's dr_ranges>)``
(:attr:`AlgorithmSpec.randomized`); for the model-based ones the ensemble then sees data from many physics.
Their nominal return, training curve and evaluation cells use the same unrandomized envs as every other
algorithm.

Other learners (:mod:`sb3_uduc.learners`): ``<learner>-nll``, ``<learner>-l2``, ``<learner>-fdiv`` and
``<learner>-uduc`` for ``td3`` (SB3), ``tqc`` and ``crossq`` (sb3-contrib, the ``[contrib]`` extra) are MBPO on
that learner (``TD3WithModel``, ... with the matching ``model_loss``; labels ``MBPO-TD3``, ``MBPO-TD3+UDUC``,
...), and ``td3``, ``tqc``, ``crossq`` its model-free algorithm at 1 gradient step per env step, like ``sac``
(SB3's / sb3-contrib's own class; TD3's ``exploration_noise`` becomes its ``action_noise``). ``sac-nll``,
``sac-l2``, ``sac-fdiv`` and ``sac-uduc`` are other names of ``nll``, ``l2``, ``fdiv`` and ``uduc``. Each
learner reads its own zoo config (``zoo_configs/<learner>_with_model.yml``).

Hyperparameters (:mod:`sb3_uduc.evaluation.algorithm_hyperparams`) and the loading of saved models
(:mod:`sb3_uduc.evaluation.saved_models`) have their own modules.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_ALIASES",
    "FAST_SAC_CLASS_PATH",
    "RANDOMIZED_ALGORITHMS",
    "SB3_SAC_CLASS_PATH",
    "SWM_CLASS_PATH",
    "AlgorithmSpec",
    "UnknownAlgorithmError",
    "get_algorithm",
    "validate_algorithms",
]


class UnknownAlgorithmError(KeyError):
    """An algorithm name that is not in :data:`ALGORITHMS` (the message lists the valid ones)."""

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class AlgorithmSpec:
    """One entry of the algorithm registry.

    :param name: registry key used on the command line (``nll``, ``uduc``, ``sac``, ...)
    :param label: legend label in tables and plots (the paper's names: ``MBPO``, ``MBPO+UDUC``, ...)
    :param class_path: ``"module:ClassName"`` of the SB3 algorithm class
    :param fixed_kwargs: constructor keyword arguments that define the variant (e.g. ``model_loss="uduc"``);
        they override the zoo config
    :param model_based: whether the class is a model-based learner (``SACWithModel``, ...: uses the full zoo
        entry) or a model-free one (keeps only the keyword arguments of :meth:`kwarg_names`)
    :param description: one line for ``--list`` and the docs
    :param randomized: trained on the domain-randomized task (the sweep's ``dr_ranges``) instead of the
        nominal one; evaluated like the others
    :param learner: the learner (:mod:`sb3_uduc.learners`): ``sac``, ``td3``, ``tqc`` or ``crossq``; its zoo
        config is ``zoo_configs/<learner>_with_model.yml``
    """

    name: str
    label: str
    class_path: str
    fixed_kwargs: Mapping[str, Any] = field(default_factory=dict)
    model_based: bool = True
    description: str = ""
    randomized: bool = False
    learner: str = "sac"

    def load_class(self) -> type[BaseAlgorithm]:
        """Import the algorithm class.

        :return: the class named by :attr:`class_path`
        :raises ImportError: for a TQC / CrossQ class without sb3-contrib (the message names the extra)
        """
        from sb3_uduc.learners import contrib_missing

        module_name, class_name = self.class_path.split(":")
        try:
            return getattr(importlib.import_module(module_name), class_name)
        except ImportError as exc:
            if "[contrib]" in str(exc) or not (exc.name or "").startswith("sb3_contrib"):
                raise
            raise ImportError(contrib_missing(f"the sweep's {self.name!r}")) from exc

    @property
    def zoo_name(self) -> str:
        """The learner's zoo config name (``sac_with_model``, ``td3_with_model``, ...; the registry's)."""
        from sb3_uduc.registry import get_learner

        return get_learner(self.learner).zoo_name

    def kwarg_names(self) -> set[str]:
        """The constructor arguments of the class (``policy`` included).

        :return: names
        """
        if self.model_based:
            return {"policy", *self.load_class().valid_kwargs()}  # type: ignore[attr-defined]
        if self.class_path == FAST_SAC_CLASS_PATH:
            from sb3_uduc.fast_sac import FastSAC

            return {"policy", *FastSAC.valid_kwargs()}
        from sb3_uduc.learners import get_learner

        return {"policy", *get_learner(self.learner).model_free_kwarg_names()}

    def make(self, policy: Any, env: Any, **kwargs: Any) -> BaseAlgorithm:
        """Build the algorithm (model-free TD3 gets its ``exploration_noise`` as ``action_noise``).

        :param policy: policy name or class
        :param env: the training env
        :param kwargs: constructor keyword arguments
        :return: the algorithm
        """
        if self.model_based or self.class_path == FAST_SAC_CLASS_PATH:
            return self.load_class()(policy, env, **kwargs)
        from sb3_uduc.learners import make_model_free

        return make_model_free(self.learner, policy, env, **kwargs)


#: Class path of the SAC-based model-based learner, as recorded in the cells (the module re-exports
#: :class:`sb3_uduc.learners.sac.SACWithModel`).
SWM_CLASS_PATH = "sb3_uduc.sac_with_model:SACWithModel"
#: Class path of :class:`sb3_uduc.fast_sac.FastSAC` (the model-free ``sac`` references).
FAST_SAC_CLASS_PATH = "sb3_uduc.fast_sac:FastSAC"
#: Class path of Stable-Baselines3's own SAC (the ``sac`` models of older sweeps).
SB3_SAC_CLASS_PATH = "stable_baselines3:SAC"


def _other_learners() -> dict[str, AlgorithmSpec]:
    """MBPO with each loss on TD3, TQC and CrossQ, and their model-free references (see the module docstring)."""
    from sb3_uduc.learners import LEARNERS

    out: dict[str, AlgorithmSpec] = {}
    suffix = {"nll": "", "l2": "+L2", "fdiv": "+FDIV", "uduc": "+UDUC"}
    for learner in LEARNERS.values():
        if learner.name == "sac":
            continue
        for loss, tail in suffix.items():
            name = f"{learner.name}-{loss}"
            out[name] = AlgorithmSpec(
                name,
                f"MBPO-{learner.label}{tail}",
                learner.model_based,
                {"model_loss": loss},
                description=f"MBPO on {learner.label} ({loss} ensemble loss)",
                learner=learner.name,
            )
        out[learner.name] = AlgorithmSpec(
            learner.name,
            learner.label,
            learner.model_free,
            {"gradient_steps": 1},
            model_based=False,
            description=f"model-free reference: {learner.label} at 1 gradient step per env step",
            learner=learner.name,
        )
    return out


#: The algorithms of the sweep, keyed by command-line name.
ALGORITHMS: dict[str, AlgorithmSpec] = {
    "nll": AlgorithmSpec(
        "nll", "MBPO", SWM_CLASS_PATH, {"model_loss": "nll"}, description="MBPO (NLL ensemble loss)"
    ),
    "l2": AlgorithmSpec(
        "l2", "MBPO+L2", SWM_CLASS_PATH, {"model_loss": "l2"}, description="MBPO + L2 regularizer"
    ),
    "fdiv": AlgorithmSpec(
        "fdiv",
        "MBPO+FDIV",
        SWM_CLASS_PATH,
        {"model_loss": "fdiv"},
        description="MBPO + f-divergence regularizer",
    ),
    "uduc": AlgorithmSpec(
        "uduc", "MBPO+UDUC", SWM_CLASS_PATH, {"model_loss": "uduc"}, description="MBPO + UDUC loss"
    ),
    "sac": AlgorithmSpec(
        "sac",
        "SAC",
        FAST_SAC_CLASS_PATH,
        {"gradient_steps": 1},
        model_based=False,
        description="model-free reference: FastSAC at 1 gradient step per env step",
    ),
    "sac-utd": AlgorithmSpec(
        "sac-utd",
        "SAC (matched UTD)",
        FAST_SAC_CLASS_PATH,
        {},
        model_based=False,
        description="FastSAC at the zoo entry's gradient_steps (the model-based learners' update rate)",
    ),
    "nll-dr": AlgorithmSpec(
        "nll-dr",
        "MBPO+DR",
        SWM_CLASS_PATH,
        {"model_loss": "nll"},
        description="nll trained with domain randomization (the sweep's dr_ranges)",
        randomized=True,
    ),
    "uduc-dr": AlgorithmSpec(
        "uduc-dr",
        "MBPO+UDUC+DR",
        SWM_CLASS_PATH,
        {"model_loss": "uduc"},
        description="uduc trained with domain randomization (the sweep's dr_ranges)",
        randomized=True,
    ),
    "sac-dr": AlgorithmSpec(
        "sac-dr",
        "SAC+DR",
        FAST_SAC_CLASS_PATH,
        {"gradient_steps": 1},
        model_based=False,
        description="sac (FastSAC, 1 gradient step per env step) trained with domain randomization",
        randomized=True,
    ),
}

ALGORITHMS.update(_other_learners())

#: Other names of registered algorithms (``sac-uduc`` is ``uduc``: MBPO on SAC).
ALGORITHM_ALIASES: dict[str, str] = {f"sac-{loss}": loss for loss in ("nll", "l2", "fdiv", "uduc")}

#: Algorithms trained on the domain-randomized task (:attr:`AlgorithmSpec.randomized`).
RANDOMIZED_ALGORITHMS: tuple[str, ...] = tuple(name for name, spec in ALGORITHMS.items() if spec.randomized)


def get_algorithm(name: str) -> AlgorithmSpec:
    """Look an algorithm up in the registry.

    :param name: registry key (case-insensitive)
    :return: its :class:`AlgorithmSpec`
    :raises UnknownAlgorithmError: for a name that is not registered; the message lists the valid names
    """
    key = name.lower()
    key = ALGORITHM_ALIASES.get(key, key)
    if key not in ALGORITHMS:
        raise UnknownAlgorithmError(f"unknown algorithm {name!r}; valid algorithms: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[key]


def validate_algorithms(names: Sequence[str]) -> list[str]:
    """Normalize and check a list of algorithm names (duplicates removed, order kept).

    :param names: algorithm names
    :return: the lower-cased names
    :raises UnknownAlgorithmError: for any unknown name
    """
    out: list[str] = []
    for name in names:
        key = get_algorithm(name).name
        if key not in out:
            out.append(key)
    if not out:
        raise UnknownAlgorithmError(f"no algorithm given; valid algorithms: {', '.join(ALGORITHMS)}")
    return out
