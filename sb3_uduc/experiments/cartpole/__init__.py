"""The cart-pole study of the paper (Sec. 4.3, Fig. 6 and 7): physics-parameter ensembles driving CEM-MPC.

One command reproduces the three results and writes PNGs + CSVs into ``--out`` (default ``results/cartpole``)::

    python -m sb3_uduc cartpole            # default size (about 20 min on 2 idle cores)
    python -m sb3_uduc cartpole --quick    # smoke test, ~10 s: checks that everything runs, numbers meaningless

1. **Learned parameters** (``learned_params.png/.csv``, ``mismatch.csv``): the B = 9 learned ``(m_b, l_b)`` of
   every method and seed over a heat map of the prediction mismatch
   ``E_{s,a} ||f(s,a; m_train, l_train) - f(s,a; m, l)||^2`` (mean next states, ``(s, a)`` uniform in the upright
   box ``|x| <= 2.4, |x_dot| <= 2, |theta| <= 12 deg, |theta_dot| <= 2, |a| <= 1``).
2. **Testing curves** (``testing_curves.png/.csv``, ``robust_auc.csv``): episode reward vs pole mass in
   [0.05, 10] and vs pole length in [0.3, 3] (the other parameter nominal), median and 25-75 % band over seeds x
   episodes, dashed line at the training value, Robust-AUC (:mod:`sb3_uduc.evaluation.robust_auc`, mean curve)
   in the legend.
3. **Ablations** (``ablations.png/.csv``): UDUC's Robust-AUC (mean of the mass and length AUCs) vs ``1/tau``,
   vs the number of members B, and with vs without self-regularization.

Training follows Algorithm 2 / Table 6: 500 steps on the nominal task (m = 0.1, l = 1.0) with CEM-MPC on the
current model (target parameters), a model update every 100 steps (``epochs`` passes of batch-32 Adam steps,
lr 1e-3, see :class:`~sb3_uduc.control.physics_trainer.PhysicsEnsembleTrainer`). Methods: ``uduc`` (UDUC loss),
``ensemble`` (NLL), ``single`` (all members = training parameters), ``uniform`` (3 x 3 log-grid around them).

The package: :mod:`~sb3_uduc.experiments.cartpole.config` (methods, :class:`ModelSpec`, :class:`StudyConfig`),
:mod:`~sb3_uduc.experiments.cartpole.training` (the methods' ensembles and Algorithm 2),
:mod:`~sb3_uduc.experiments.cartpole.evaluation` (CEM-MPC episodes, Robust-AUC, the mismatch map),
:mod:`~sb3_uduc.experiments.cartpole.runner` (the jobs and :func:`run_study`),
:mod:`~sb3_uduc.experiments.cartpole.report` and :mod:`~sb3_uduc.experiments.cartpole.figures` (outputs),
:mod:`~sb3_uduc.experiments.cartpole.cli` (the command line).
"""

from __future__ import annotations

from sb3_uduc.experiments.cartpole.cli import main
from sb3_uduc.experiments.cartpole.config import METHODS, ModelSpec, StudyConfig
from sb3_uduc.experiments.cartpole.evaluation import evaluate_model, mismatch_map
from sb3_uduc.experiments.cartpole.runner import run_study
from sb3_uduc.experiments.cartpole.training import train_model

__all__ = [
    "METHODS",
    "ModelSpec",
    "StudyConfig",
    "evaluate_model",
    "main",
    "mismatch_map",
    "run_study",
    "train_model",
]
