"""Sample efficiency: evaluation return vs env steps for SAC and SACWithModel (nll = MBPO, uduc = MBPO+UDUC).

All learners use the same zoo entry (default ``UDUC/WalkerStand-v0@cpu``: 2x256 SAC nets, 1 gradient step per
env step; SAC keeps only the SAC keyword arguments). Every ``--eval-freq`` env steps SB3's ``EvalCallback``
runs ``--eval-episodes`` deterministic episodes on a separate env. Writes ``<out>/sample_efficiency.csv``
(one row per learner and evaluation), ``<out>/sample_efficiency.json`` (settings, wall times),
``<out>/sample_efficiency.png`` and SB3's ``<out>/evaluations_<learner>/evaluations.npz``.

    python benchmarks/sample_efficiency.py                                   # the recorded run (~16 min, loaded)
    python benchmarks/sample_efficiency.py --steps 3000 --eval-freq 500      # a quick look
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch as th
from rich.console import Console
from rich.table import Table
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.monitor import Monitor

from sb3_uduc.envs import make_env
from sb3_uduc.sac_with_model import SACWithModel
from sb3_uduc.train import resolve_hyperparams

#: learner name -> (algo for resolve_hyperparams, fixed overrides)
LEARNERS: dict[str, tuple[str, dict[str, Any]]] = {
    "sac": ("sac", {}),
    "nll": ("sac_with_model", {"model_loss": "nll"}),
    "uduc": ("sac_with_model", {"model_loss": "uduc"}),
}


def run_one(name: str, args: argparse.Namespace) -> dict[str, Any]:
    """Train one learner with periodic evaluation.

    :param name: key of :data:`LEARNERS`
    :param args: parsed arguments
    :return: evaluation curve and wall time
    """
    algo, fixed = LEARNERS[name]
    overrides: dict[str, Any] = dict(fixed)
    if args.learning_starts is not None:
        overrides["learning_starts"] = args.learning_starts
    kwargs, _ = resolve_hyperparams(args.env, None, args.variant, algo, overrides)
    policy = kwargs.pop("policy")
    env = Monitor(make_env(args.env))
    if algo == "sac":
        model: Any = SAC(policy, env, seed=args.seed, device="cpu", **kwargs)
    else:
        model = SACWithModel(policy, env, seed=args.seed, device="cpu", zoo_variant=None, **kwargs)
    eval_cb = EvalCallback(
        Monitor(make_env(args.env)),
        n_eval_episodes=args.eval_episodes,
        eval_freq=args.eval_freq,
        deterministic=True,
        log_path=str(
            Path(args.out) / f"evaluations_{name}"
        ),  # EvalCallback records results only with a log path
        verbose=0,
    )
    t0 = time.perf_counter()
    model.learn(args.steps, callback=eval_cb, progress_bar=not args.no_progress)
    wall = time.perf_counter() - t0
    results = np.asarray(eval_cb.evaluations_results, dtype=float)
    return {
        "learner": name,
        "timesteps": [int(t) for t in eval_cb.evaluations_timesteps],
        "mean": results.mean(axis=1).tolist() if results.size else [],
        "std": results.std(axis=1).tolist() if results.size else [],
        "wall_s": wall,
        "timings": dict(getattr(model, "timings", {})),
    }


def plot(runs: list[dict[str, Any]], path: Path, title: str) -> None:
    """Return-vs-steps curves (mean ± std over evaluation episodes).

    :param runs: outputs of :func:`run_one`
    :param path: PNG path
    :param title: figure title
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = {"sac": "SAC", "nll": "MBPO (nll)", "uduc": "MBPO+UDUC"}
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for run in runs:
        t, m, s = np.array(run["timesteps"]), np.array(run["mean"]), np.array(run["std"])
        ax.plot(t, m, marker="o", ms=3, label=labels.get(run["learner"], run["learner"]))
        ax.fill_between(t, m - s, m + s, alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="UDUC/WalkerStand-v0")
    p.add_argument("--variant", default="cpu")
    p.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=list(LEARNERS))
    p.add_argument("--steps", type=int, default=8000, help="env steps per learner")
    p.add_argument("--learning-starts", type=int, default=None, help="override the entry's learning_starts")
    p.add_argument("--eval-freq", type=int, default=1000)
    p.add_argument("--eval-episodes", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args()
    th.set_num_threads(args.threads)
    console = Console(width=120)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for name in args.learners:
        console.print(f"[bold]{name}[/bold] on {args.env} ({args.variant}), {args.steps} steps")
        runs.append(run_one(name, args))
    with (out / "sample_efficiency.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["learner", "timesteps", "mean_return", "std_return"])
        for run in runs:
            for t, m, s in zip(run["timesteps"], run["mean"], run["std"], strict=True):
                writer.writerow([run["learner"], t, f"{m:.2f}", f"{s:.2f}"])
    meta = {
        "env": args.env,
        "variant": args.variant,
        "steps": args.steps,
        "learning_starts": args.learning_starts,
        "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes,
        "seed": args.seed,
        "threads": args.threads,
        "load_avg_1min_at_end": os.getloadavg()[0],
        "runs": runs,
    }
    (out / "sample_efficiency.json").write_text(json.dumps(meta, indent=2))
    plot(runs, out / "sample_efficiency.png", f"{args.env} ({args.variant} config), seed {args.seed}")
    table = Table(title="evaluation return (mean over episodes)")
    table.add_column("env steps", justify="right")
    for run in runs:
        table.add_column(run["learner"], justify="right")
    for i, t in enumerate(runs[0]["timesteps"]):
        table.add_row(str(t), *(f"{r['mean'][i]:.1f}" if i < len(r["mean"]) else "" for r in runs))
    table.add_row("wall s", *(f"{r['wall_s']:.0f}" for r in runs))
    console.print(table)
    console.print(f"wrote {out}/sample_efficiency.{{csv,json,png}}")


if __name__ == "__main__":
    main()
