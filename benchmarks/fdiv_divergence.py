"""FDIV's regularizer on raw regression means diverges; the squashed default does not (walker_stand data).

Collects random-policy transitions of ``UDUC/WalkerStand-v0``, then trains a 5-member ensemble (4x200, SAC's
model settings: lr 1e-3, 200 gradient steps per round) with ``loss="fdiv"`` and Table 5's ``lambda = 0.01``,
and prints after every round the held-out MSE, the regularizer and the members' spread and largest mean at a
fixed batch of the widened FDIV inputs (``N(0, 5^2)`` in normalized units). ``--squash none`` is the raw form
that killed the study's MBPO+FDIV cell; ``--loss nll`` is the reference; ``--loss l2`` trains the study's
MBPO+L2 model (Table 5's ``lambda = 0.1`` on each member's weight norm) on the same data, to see whether the
penalty holds the model back (RESULTS.md, the walker study's L2 rows).

    python benchmarks/fdiv_divergence.py --squash none --rounds 2
    python benchmarks/fdiv_divergence.py --squash tanh --rounds 8
    python benchmarks/fdiv_divergence.py --loss nll --rounds 8
    python benchmarks/fdiv_divergence.py --loss l2 --rounds 8
    python benchmarks/fdiv_divergence.py --loss l2 --nll-reduction sum --rounds 8
"""

from __future__ import annotations

import argparse
import json
import time

import torch

import sb3_uduc  # noqa: F401  (registers the UDUC/ IDs)
from sb3_uduc.dynamics import EnsembleTrainer, NonFiniteLossError, ProbabilisticEnsemble
from sb3_uduc.model_check import collect_transitions


def main() -> None:
    """Run the rounds and print one JSON line per round."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--squash", choices=("tanh", "none"), default="tanh", help="fdiv_squash of the trainer"
    )
    parser.add_argument("--loss", choices=("fdiv", "nll", "l2"), default="fdiv")
    parser.add_argument(
        "--nll-reduction", choices=("mean", "sum"), default="mean", help="NLL reduction over the output dims"
    )
    parser.add_argument("--rounds", type=int, default=8, help="training rounds of 200 gradient steps")
    parser.add_argument("--steps", type=int, default=10_000, help="random-policy env steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    obs, act, nxt, rew = collect_transitions("UDUC/WalkerStand-v0", args.steps, args.seed).arrays()
    torch.manual_seed(args.seed)
    ens = ProbabilisticEnsemble(obs.shape[1], act.shape[1], ensemble_size=5, device="cpu")
    reg_coef = {"fdiv": 0.01, "l2": 0.1}.get(args.loss)  # Table 5's walker coefficients
    trainer = EnsembleTrainer(
        ens,
        loss=args.loss,
        reg_coef=reg_coef,
        lr=1e-3,
        seed=args.seed,
        fdiv_squash=args.squash,
        nll_reduction=args.nll_reduction,
    )
    x_tilde = 5.0 * torch.randn(256, ens.in_dim, generator=torch.Generator().manual_seed(args.seed + 1))
    start = time.perf_counter()
    for rnd in range(args.rounds):
        try:
            info = trainer.fit(obs, act, nxt, rew, max_steps=200)
        except NonFiniteLossError as err:
            print(json.dumps({"round": rnd, "failed": str(err)}))
            break
        with torch.no_grad():
            means = ens(x_tilde)[0]
        print(
            json.dumps(
                {
                    "round": rnd,
                    "gradient_steps": trainer.num_updates,
                    "holdout_mse": round(info["holdout_mse"], 4),
                    "regularizer": float(f"{info['regularizer']:.4g}"),
                    "spread_at_widened_inputs": float(
                        f"{(means - means.mean(0)).square().mean().item():.4g}"
                    ),
                    "max_abs_mean_at_widened_inputs": float(f"{means.abs().max().item():.4g}"),
                    "elapsed_s": round(time.perf_counter() - start, 1),
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
