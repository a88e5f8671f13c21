"""How well a saved model-based learner's ensemble predicts its own policy's transitions (a study cell's zip).

Loads each ``SACWithModel`` zip (e.g. a sweep's ``models/<algo>-seed<k>.zip``), runs its stochastic policy for
``--steps`` steps on the training env, and prints one JSON line per model: the R^2 of the ensemble-mean
prediction of ``[delta obs, reward]`` on those transitions (:func:`sb3_uduc.dynamics.holdout.holdout_r2`; median
and minimum over the dimensions, and the reward's), each member's weight norm ``||theta_b||`` and how much the
standardized mean prediction varies over the rows (0: the model predicts a constant).

    python benchmarks/saved_model_fit.py results/eval/study_l2/models/l2-seed1.zip
    python benchmarks/saved_model_fit.py results/eval/study-walker_stand/models/*.zip --steps 5000
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

import sb3_uduc  # noqa: F401  (registers the UDUC/ IDs)
from sb3_uduc import SACWithModel
from sb3_uduc.dynamics.holdout import holdout_r2
from sb3_uduc.model_check import collect_transitions


def fit_of(path: str, env_id: str | None, steps: int, seed: int) -> dict[str, object]:
    """The ensemble's fit on ``steps`` transitions of the saved policy.

    :param path: the zip
    :param env_id: env to roll out in (``None``: the model's own training env ID)
    :param steps: env steps
    :param seed: env reset seed
    :return: the figures of one JSON line
    """
    model = SACWithModel.load(path, device="cpu")
    env_id = env_id or model.env_id
    if env_id is None:
        raise SystemExit(f"{path}: the model records no env ID; pass --env")
    o, a, n, r = (
        torch.as_tensor(x)
        for x in collect_transitions(
            env_id, steps, seed, policy=lambda obs: model.predict(obs, deterministic=False)[0]
        ).arrays()
    )
    ens = model.ensemble
    with torch.no_grad():
        x = ens.normalize_inputs(o, a)
        r2 = holdout_r2(ens, x, o, ens.targets(o, n, r)).numpy()
        norms = [
            float(torch.sqrt(sum(p[b].square().sum() for p in ens.network_parameters())))
            for b in range(ens.ensemble_size)
        ]
        mean, _ = ens(x)
    return {
        "model": path,
        "env_id": env_id,
        "loss": model.model_loss,
        "return_per_1000_steps": round(float(r.sum()) * 1000 / steps, 1),
        "r2_median": round(float(np.nanmedian(r2)), 4),
        "r2_min": round(float(np.nanmin(r2)), 4),
        "r2_reward": round(float(r2[-1]), 4),
        "weight_norm_per_member": [round(v, 3) for v in norms],
        "std_of_mean_over_rows": round(float(mean.std(dim=1).mean()), 4),
    }


def main() -> None:
    """Command line: one JSON line per zip."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("models", nargs="+", help="SACWithModel zips")
    p.add_argument("--env", help="env ID to roll out in (default: the model's training env)")
    p.add_argument("--steps", type=int, default=2000, help="env steps per model (default: %(default)s)")
    p.add_argument("--seed", type=int, default=123, help="env reset seed (default: %(default)s)")
    args = p.parse_args()
    torch.set_num_threads(1)
    for path in args.models:
        print(json.dumps(fit_of(path, args.env, args.steps, args.seed)), flush=True)


if __name__ == "__main__":
    main()
