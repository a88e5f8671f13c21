"""The model-based wrapper: MBPO's machinery for any SB3 / sb3-contrib off-policy learner.

* :mod:`~sb3_uduc.model_based.core` -- :class:`ModelBasedMixin`: construction (zoo-config defaults, option
  checks), the rollout callback in ``learn()``, the mixed-sampling replay buffer
  (:class:`~sb3_uduc.buffers.MixedReplayBuffer`), ``time/*`` logging, threads and the slow-run warning;
* :mod:`~sb3_uduc.model_based.rollouts` -- ensemble, trainer, synthetic buffer, the schedule of the model
  updates, ModelEnv rollouts, ``model/*`` logging;
* :mod:`~sb3_uduc.model_based.persistence` -- save/load of the ensemble and its resume state, the synthetic
  buffer beside the replay buffer, the load errors;
* :mod:`~sb3_uduc.model_based.options` -- the learners' signatures and docstrings made from the one definition
  of the model options (:class:`~sb3_uduc.hyperparams.model_options.ModelOptions`), the handling of explicit
  constructor arguments.

The learners built on it are in :mod:`sb3_uduc.learners` (``SACWithModel``, ``TD3WithModel``, ``TQCWithModel``,
``CrossQWithModel``).
"""

from sb3_uduc.model_based.core import ModelBasedMixin
from sb3_uduc.model_based.options import (
    COMMON_MODEL_DEFAULTS,
    LEARNER_OPTION_DEFAULTS,
    MODEL_OPTION_DOCS,
    ModelOptions,
    UnknownOptionError,
    compose_docstring,
    records_passed_arguments,
)
from sb3_uduc.model_based.persistence import check_saved_zip, synthetic_buffer_path

__all__ = [
    "COMMON_MODEL_DEFAULTS",
    "LEARNER_OPTION_DEFAULTS",
    "MODEL_OPTION_DOCS",
    "ModelBasedMixin",
    "ModelOptions",
    "UnknownOptionError",
    "check_saved_zip",
    "compose_docstring",
    "records_passed_arguments",
    "synthetic_buffer_path",
]
