"""Settings shared by the tests: a model-based learner small enough to train a sweep cell in seconds."""

from __future__ import annotations

from typing import Any

#: hyperparameters of a tiny model-based sweep cell: small nets, two members, the model every 100 steps,
#: 10 rollouts per step (a sweep's ``hyperparams``, layered over the zoo entry)
TINY_SWEEP_HYPERPARAMS: dict[str, Any] = {
    "learning_starts": 100,
    "batch_size": 32,
    "policy_kwargs": {"net_arch": [16, 16]},
    "model_hidden": [16, 16],
    "ensemble_size": 2,
    "model_train_freq": 100,
    "rollouts_per_step": 10,
}
