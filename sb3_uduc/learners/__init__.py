"""The learners: :class:`~sb3_uduc.learners.sac.SACWithModel`, :class:`~sb3_uduc.learners.td3.TD3WithModel`,
:class:`~sb3_uduc.learners.tqc.TQCWithModel` and :class:`~sb3_uduc.learners.crossq.CrossQWithModel` (each in
its module, imported on use), and their registry, defined in :mod:`sb3_uduc.registry` and re-exported here.
"""

from __future__ import annotations

from sb3_uduc.registry import (
    ALGO_NAMES,
    CONTRIB_INSTALL_HINT,
    LEARNERS,
    ZOO_NAMES,
    Learner,
    contrib_missing,
    get_learner,
    learner_of_policy_module,
    learner_of_zoo_name,
    make_model_free,
    model_based_class_names,
    model_free_defaults,
    normal_action_noise,
)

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
    "model_free_defaults",
    "normal_action_noise",
]
