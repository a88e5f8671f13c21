"""The one learner registry: each SB3 / sb3-contrib off-policy algorithm and its model-based version.

* ``sac``: :class:`stable_baselines3.SAC` and :class:`~sb3_uduc.learners.sac.SACWithModel`;
* ``td3``: :class:`stable_baselines3.TD3` and :class:`~sb3_uduc.learners.td3.TD3WithModel`;
* ``tqc``: :class:`sb3_contrib.TQC` and :class:`~sb3_uduc.learners.tqc.TQCWithModel`;
* ``crossq``: :class:`sb3_contrib.CrossQ` and :class:`~sb3_uduc.learners.crossq.CrossQWithModel`.

The name is the train CLI's model-free ``--algo``; ``<name>_with_model`` is the model-based one, its rl_zoo3
name and its bundled zoo config ``sb3_uduc/zoo_configs/<name>_with_model.yml``. TQC and CrossQ need the
optional ``[contrib]`` extra (``sb3-contrib>=2.9,<3``); nothing here imports it until one of them is used, and
then a missing package gives one :class:`ImportError` naming the extra.

Every list of learners reads this table: the train CLI's ``--algo`` choices (:data:`ALGO_NAMES`), the rl_zoo3
launcher's algorithms (:data:`ZOO_NAMES`), the zoo configs, the load errors of a saved zip
(:func:`learner_of_policy_module`), the sweep's algorithms and the lazy names of ``sb3_uduc``. It imports
nothing of the package (the classes are ``"module:Class"`` strings, imported on use), so that any module may
read it; :mod:`sb3_uduc.learners` re-exports it.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "ALGO_NAMES",
    "CONTRIB_INSTALL_HINT",
    "LEARNERS",
    "ZOO_NAMES",
    "Learner",
    "contrib_missing",
    "get_learner",
    "learner_of_policy_module",
    "learner_of_zoo_name",
    "make_model_free",
    "model_based_class_names",
]

#: How to install sb3-contrib for TQC and CrossQ.
CONTRIB_INSTALL_HINT = (
    'pip install -e ".[contrib]" in a clone of sb3-uduc (or pip install "sb3-contrib>=2.9,<3")'
)


def contrib_missing(what: str) -> str:
    """The message of the ImportError raised when ``what`` needs sb3-contrib and it is not installed.

    :param what: e.g. ``"TQCWithModel"``
    :return: the message
    """
    return f"{what} needs sb3-contrib (the optional [contrib] extra): {CONTRIB_INSTALL_HINT}"


def _import(path: str, what: str, contrib: bool) -> Any:
    module_name, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module_name), name)
    except ImportError as exc:
        if contrib and "[contrib]" not in str(exc) and (exc.name or "").startswith("sb3_contrib"):
            raise ImportError(contrib_missing(what)) from exc
        raise


@dataclass(frozen=True)
class Learner:
    """One learner of the registry.

    :param name: ``sac``, ``td3``, ``tqc`` or ``crossq`` (the train CLI's model-free ``--algo``)
    :param label: display name (``"TQC"``)
    :param model_free: ``"module:Class"`` of the model-free algorithm
    :param model_based: ``"module:Class"`` of its model-based version
    :param policy_module: module of its policies (tells a saved zip's learner)
    :param contrib: needs sb3-contrib
    :param model_free_extras: options of the model-based learner's zoo entries that :func:`make_model_free`
        turns into the model-free algorithm's arguments (TD3's ``exploration_noise`` -> ``action_noise``)
    """

    name: str
    label: str
    model_free: str
    model_based: str
    policy_module: str
    contrib: bool = False
    model_free_extras: tuple[str, ...] = ()

    @property
    def zoo_name(self) -> str:
        """``<name>_with_model``: the model-based ``--algo``, the rl_zoo3 name and the zoo YAML's stem."""
        return f"{self.name}_with_model"

    def available(self) -> bool:
        """:return: whether its packages are installed (sb3-contrib for TQC and CrossQ)"""
        return not self.contrib or importlib.util.find_spec("sb3_contrib") is not None

    def model_based_class(self) -> Any:
        """:return: the model-based class (imported now)"""
        return _import(self.model_based, self.model_based.partition(":")[2], self.contrib)

    def model_free_class(self) -> Any:
        """:return: the model-free class (imported now)"""
        return _import(self.model_free, self.model_free.partition(":")[2], self.contrib)

    def model_free_kwarg_names(self) -> list[str]:
        """Keyword arguments :func:`make_model_free` takes: the model-free class's plus :attr:`model_free_extras`.

        :return: names (without ``policy``, ``env``, ``_init_setup_model``)
        """
        skip = {"self", "policy", "env", "_init_setup_model", "kwargs"}
        names = [p for p in inspect.signature(self.model_free_class().__init__).parameters if p not in skip]
        return [*names, *self.model_free_extras]

    def model_free_options(self, options: Mapping[str, Any], keep: Iterable[str] = ()) -> dict[str, Any]:
        """The options of a model-based learner's entry that its model-free algorithm takes (model options
        dropped): the one filter of ``train --algo <name>``, :func:`make_model_free` and the rl_zoo3 launcher.

        :param options: option name -> value (a zoo entry, keyword arguments)
        :param keep: other names to keep (``policy``, ``n_timesteps``, rl_zoo3's own entry keys)
        :return: the kept options, in their order (:meth:`model_free_kwarg_names` and ``keep``)
        """
        names = {*self.model_free_kwarg_names(), *keep}
        return {k: v for k, v in options.items() if k in names}


#: The learners, by name.
LEARNERS: dict[str, Learner] = {
    "sac": Learner(
        "sac",
        "SAC",
        "stable_baselines3:SAC",
        "sb3_uduc.learners.sac:SACWithModel",
        "stable_baselines3.sac.policies",
    ),
    "td3": Learner(
        "td3",
        "TD3",
        "stable_baselines3:TD3",
        "sb3_uduc.learners.td3:TD3WithModel",
        "stable_baselines3.td3.policies",
        model_free_extras=("exploration_noise",),
    ),
    "tqc": Learner(
        "tqc",
        "TQC",
        "sb3_contrib:TQC",
        "sb3_uduc.learners.tqc:TQCWithModel",
        "sb3_contrib.tqc.policies",
        True,
    ),
    "crossq": Learner(
        "crossq",
        "CrossQ",
        "sb3_contrib:CrossQ",
        "sb3_uduc.learners.crossq:CrossQWithModel",
        "sb3_contrib.crossq.policies",
        True,
    ),
}


#: The model-based learners' names (``<learner>_with_model``): rl_zoo3's algorithms, the zoo YAML stems.
ZOO_NAMES: tuple[str, ...] = tuple(learner.zoo_name for learner in LEARNERS.values())

#: The train CLI's ``--algo`` choices: each learner's model-based version, then its model-free algorithm.
ALGO_NAMES: tuple[str, ...] = tuple(n for lrn in LEARNERS.values() for n in (lrn.zoo_name, lrn.name))


def model_based_class_names() -> dict[str, str]:
    """:return: ``{"SACWithModel": "sb3_uduc.learners.sac", ...}``: each model-based class and its module"""
    return {lrn.model_based.partition(":")[2]: lrn.model_based.partition(":")[0] for lrn in LEARNERS.values()}


def get_learner(name: str) -> Learner:
    """A learner by name.

    :param name: ``sac``, ``td3``, ``tqc`` or ``crossq`` (case-insensitive)
    :return: its :class:`Learner`
    :raises ValueError: for another name (the message lists the valid ones)
    """
    key = name.lower()
    if key not in LEARNERS:
        raise ValueError(f"unknown learner {name!r}; valid learners: {', '.join(LEARNERS)}")
    return LEARNERS[key]


def learner_of_zoo_name(zoo_name: str) -> Learner:
    """The learner whose model-based version is called ``zoo_name`` (``"td3_with_model"`` -> td3).

    :param zoo_name: ``<learner>_with_model``
    :return: the learner
    :raises ValueError: for another name (the message lists the valid ones)
    """
    for learner in LEARNERS.values():
        if learner.zoo_name == zoo_name:
            return learner
    valid = ", ".join(learner.zoo_name for learner in LEARNERS.values())
    raise ValueError(f"unknown model-based algorithm {zoo_name!r}; valid choices: {valid}")


def learner_of_policy_module(module: str | None) -> Learner | None:
    """The learner whose policies live in ``module`` (as saved in a zip's ``policy_class``).

    :param module: e.g. ``"stable_baselines3.td3.policies"``
    :return: the learner, or ``None`` for an unknown module
    """
    return next((lrn for lrn in LEARNERS.values() if lrn.policy_module == module), None)


def make_model_free(name: str, policy: Any, env: Any, **kwargs: Any) -> Any:
    """Build the model-free algorithm of a learner from a model-based learner's settings.

    Model options are dropped (:meth:`Learner.model_free_options`); TD3's
    ``exploration_noise`` becomes SB3's ``action_noise`` (``NormalActionNoise`` of that standard deviation in the
    scaled action space) unless ``action_noise`` is given.

    :param name: learner name
    :param policy: policy name or class
    :param env: env or VecEnv
    :param kwargs: keyword arguments (those of the model-based learner's zoo entry, say)
    :return: the algorithm
    """
    learner = get_learner(name)
    kwargs = learner.model_free_options(kwargs)
    noise = kwargs.pop("exploration_noise", None)
    if noise and kwargs.get("action_noise") is None:
        kwargs["action_noise"] = normal_action_noise(float(noise), env.action_space)
    return learner.model_free_class()(policy, env, **kwargs)


def normal_action_noise(std: float, action_space: Any) -> Any:
    """SB3's ``NormalActionNoise`` with standard deviation ``std`` in the scaled action space ``[-1, 1]``.

    :param std: standard deviation (> 0)
    :param action_space: a ``Box`` action space
    :return: the noise
    """
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise

    dim = int(np.prod(action_space.shape))
    return NormalActionNoise(mean=np.zeros(dim), sigma=float(std) * np.ones(dim))


def model_free_defaults(name: str) -> Mapping[str, Any]:
    """The model-free class's signature defaults (for tests and docs).

    :param name: learner name
    :return: ``{argument: default}``
    """
    params = inspect.signature(get_learner(name).model_free_class().__init__).parameters
    return {k: p.default for k, p in params.items() if p.default is not inspect.Parameter.empty}
