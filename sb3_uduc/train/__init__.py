"""``python -m sb3_uduc train``: train a model-based learner (or its model-free algorithm) from a zoo config.

Example (the CPU-sized walker entry, MBPO + UDUC)::

    python -m sb3_uduc train --env UDUC/WalkerStand-v0 --conf zoo_configs/sac_with_model.yml --variant cpu

``--algo`` names the learner, one scheme for all (:mod:`sb3_uduc.learners`): ``sac_with_model`` (the default),
``td3_with_model``, ``tqc_with_model`` and ``crossq_with_model`` are the model-based learners (MBPO,
``--model-loss nll|l2|fdiv|uduc``); ``sac``, ``td3``, ``tqc`` and ``crossq`` are the model-free algorithms of
SB3 / sb3-contrib with the same entry's settings, model options dropped (TD3's ``exploration_noise`` becomes
SB3's ``action_noise``). Each learner reads its own bundled file ``zoo_configs/<learner>_with_model.yml``
unless ``--conf`` is given; ``tqc*`` and ``crossq*`` need the ``[contrib]`` extra.

Writes into ``<log-folder>/<algo>/<env>_<seed>/``: ``model.zip``, ``config.yml`` (the resolved
hyperparameters), ``monitor.csv`` (training episodes), ``progress.csv`` (SB3 logger: ``model/*``, ``train/*``,
``rollout/*``), tensorboard event files when tensorboard is installed, ``results.json`` (final evaluation,
wall time and its breakdown) and, every ``--save-freq`` env steps, a checkpoint (``checkpoint.zip``, its
replay buffer and, for a model-based learner, its synthetic buffer; each replaced atomically by the next).

Domain randomization (``--randomize narrow|wide|PARAM=LO:HI[:log] ...``, see
:mod:`sb3_uduc.envs.randomized.dr_ranges`): the model trains on ``make_env(--env, randomize=...)``, new physics at every
episode; the resolved ranges are written to ``config.yml`` (so ``--resume`` rebuilds the same randomized env)
and ``results.json``, the run folder is ``<env>-dr_<seed>``, and the final evaluation stays on the nominal,
unrandomized ``--env``.

Run folders are never overwritten: when ``<env>_<seed>`` already holds a run, the next free
``<env>_<seed>_<k>`` (k = 2, 3, ...) is used and printed. ``--resume RUN_FOLDER`` continues an interrupted
run from its checkpoint (model, replay buffers, schedule) to the ``n_timesteps`` in its ``config.yml``, with
SB3's resume semantics (``learn(reset_num_timesteps=False)``; the env is reset); its logs read like one
uninterrupted run (the rows written after the checkpoint are dropped, times add up over the parts). Ctrl-C
writes a checkpoint and prints one line with the step and the ``--resume`` command. The final evaluation plays
``--eval-episodes`` deterministic episodes on an env seeded with ``EVAL_SEED_OFFSET + seed``, so identical
models get identical scores.

Modules: :mod:`~sb3_uduc.train.arguments` (the options, their checks, ``--hyperparams`` parsing),
:mod:`~sb3_uduc.train.settings` (the learner, its resolved hyperparameters, the training env),
:mod:`~sb3_uduc.train.run_folders` (new runs, checkpoints, ``--resume``) and :mod:`~sb3_uduc.train.driver`
(training, the final evaluation, the entry point :func:`main`).
"""

from __future__ import annotations

from sb3_uduc.train.arguments import ALGOS, DefaultsHelpFormatter, build_parser, check_args, parse_hyperparams
from sb3_uduc.train.driver import EVAL_SEED_OFFSET, TrainConfigError, main, run
from sb3_uduc.train.run_folders import CHECKPOINT_BUFFER, CHECKPOINT_ZIP, RunCheckpoint, new_run_dir
from sb3_uduc.train.settings import resolve_hyperparams

__all__ = [
    "ALGOS",
    "CHECKPOINT_BUFFER",
    "CHECKPOINT_ZIP",
    "EVAL_SEED_OFFSET",
    "DefaultsHelpFormatter",
    "RunCheckpoint",
    "TrainConfigError",
    "build_parser",
    "check_args",
    "main",
    "new_run_dir",
    "parse_hyperparams",
    "resolve_hyperparams",
    "run",
]
