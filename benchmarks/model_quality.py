"""Model quality: held-out R^2 of the ensemble under SACWithModel's CPU schedule vs trained to convergence.

Data: ``--n`` walker_stand transitions from one SAC run (``--random`` random steps, then SAC at 1 update per
env step: "random + early-SAC" data), cached in ``<out>/data.npz``. Every 5th 1000-step episode is the test
set (split by episode, never trained on); the others arrive in order, as in a run.

For each configuration, the schedule of a run is replayed: a model update every ``--train-freq`` rows from
``--start`` on, warm-started, each capped at ``--max-steps`` gradient steps (the CPU entry's
``model_max_steps``). At the checkpoints (``--checkpoints``) the same configuration is also trained from
scratch to early stopping on the same rows (the converged reference). Reported: test R^2 of
``[delta obs, reward]`` (mean over dims, and per observation group: orientations, height, velocity, reward)
after every update and for the reference, and the time per update. Writes ``<out>/model_quality.json``.

    python benchmarks/model_quality.py                                     # all configurations (~30 min)
    python benchmarks/model_quality.py --configs nll uduc --checkpoints 5000
"""

from __future__ import annotations

import argparse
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

from sb3_uduc import tune_malloc
from sb3_uduc.dynamics import ProbabilisticEnsemble
from sb3_uduc.dynamics.trainer import EnsembleTrainer
from sb3_uduc.envs import default_reg_coef, make_env

#: name -> (loss, trainer options, ensemble options)
CONFIGS: dict[str, tuple[str, dict[str, Any], dict[str, Any]]] = {
    "nll": ("nll", {}, {}),
    "uduc": ("uduc", {}, {}),
    "nll-raw": ("nll", {"target_normalization": False}, {}),
    "nll-next": ("nll", {}, {"target": "next_obs"}),
    "uduc-next": ("uduc", {}, {"target": "next_obs"}),
}
GROUPS = {"orientations": (0, 14), "height": (14, 15), "velocity": (15, 24), "reward": (24, 25)}


def collect(path: Path, n: int, random_steps: int, seed: int) -> dict[str, np.ndarray]:
    """Collect (or load) walker_stand transitions of one SAC run.

    :param path: npz cache
    :param n: transitions
    :param random_steps: uniformly random steps first (SAC's ``learning_starts``)
    :param seed: seed
    :return: arrays ``obs``, ``actions``, ``next_obs``, ``rewards``
    """
    if path.exists():
        data = dict(np.load(path))
        if len(data["obs"]) >= n:
            return {k: v[:n] for k, v in data.items()}
    env = make_env("UDUC/WalkerStand-v0")
    model = SAC("MlpPolicy", env, learning_starts=random_steps, buffer_size=n, seed=seed, device="cpu")
    model.learn(n)
    buf = model.replay_buffer
    assert buf is not None
    size = buf.buffer_size if buf.full else buf.pos
    data = {
        "obs": buf.observations[:size, 0],
        "actions": buf.actions[:size, 0],
        "next_obs": buf.next_observations[:size, 0],
        "rewards": buf.rewards[:size, 0],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)
    return data


def make_trainer(name: str, args: argparse.Namespace, seed: int, converge: bool) -> EnsembleTrainer:
    """A fresh ensemble and trainer of the CPU entry's size for configuration ``name``.

    :param name: key of :data:`CONFIGS`
    :param args: parsed arguments
    :param seed: seed
    :param converge: no step cap (the converged reference)
    :return: trainer
    """
    loss, trainer_kwargs, model_kwargs = CONFIGS[name]
    th.manual_seed(seed)
    ens = ProbabilisticEnsemble(24, 6, ensemble_size=5, device="cpu", **model_kwargs)
    return EnsembleTrainer(
        ens,
        loss=loss,
        lr=args.lr,
        reg_coef=default_reg_coef("WalkerStand", loss),  # Table 5 (the trainer takes the number)
        max_steps=None if converge else args.max_steps,
        seed=seed,
        **trainer_kwargs,
    )


def test_r2(trainer: EnsembleTrainer, test: dict[str, th.Tensor]) -> dict[str, float]:
    """Test R^2, mean over dims and per group.

    :param trainer: trained trainer
    :param test: test tensors
    :return: ``{"all": ..., group: ...}``
    """
    ens = trainer.ensemble
    x = ens.normalize_inputs(test["obs"], test["actions"])
    y = ens.targets(test["obs"], test["next_obs"], test["rewards"])
    r2 = trainer.r2(x, test["obs"], y)
    out = {"all": float(th.nanmean(r2))}
    for group, (a, b) in GROUPS.items():
        out[group] = float(th.nanmean(r2[a:b]))
    return {k: round(v, 4) for k, v in out.items()}


def run_config(
    name: str,
    args: argparse.Namespace,
    train: dict[str, th.Tensor],
    test: dict[str, th.Tensor],
    console: Console,
) -> dict[str, Any]:
    """Replay the schedule for one configuration, with converged references at the checkpoints.

    :param name: key of :data:`CONFIGS`
    :param args: parsed arguments
    :param train: training stream tensors
    :param test: test tensors
    :param console: rich console
    :return: results
    """
    trainer = make_trainer(name, args, args.seed, converge=False)
    n_total = len(train["obs"])
    updates: list[dict[str, Any]] = []
    references: list[dict[str, Any]] = []
    checkpoints = sorted(c for c in args.checkpoints if c <= n_total)
    n = args.start
    while n <= n_total:
        rows = {k: v[:n] for k, v in train.items()}
        info = trainer.fit(rows["obs"], rows["actions"], rows["next_obs"], rows["rewards"])
        updates.append(
            {
                "rows": n,
                "steps": int(info["train_steps"]),
                "fit_s": round(info["fit_time_s"], 2),
                "holdout_r2": round(info["holdout_r2"], 4),
                "test_r2": test_r2(trainer, test),
            }
        )
        for c in checkpoints:
            if n <= c < n + args.train_freq:
                ref = make_trainer(name, args, args.seed + 100, converge=True)
                r = ref.fit(rows["obs"], rows["actions"], rows["next_obs"], rows["rewards"])
                references.append(
                    {
                        "rows": n,
                        "steps": int(r["train_steps"]),
                        "fit_s": round(r["fit_time_s"], 1),
                        "test_r2": test_r2(ref, test),
                    }
                )
                console.print(
                    f"{name} @ {n} rows: schedule R2 {updates[-1]['test_r2']['all']:.3f} "
                    f"vs converged {references[-1]['test_r2']['all']:.3f} ({r['train_steps']:.0f} steps)"
                )
        n += args.train_freq
    fit_s = [u["fit_s"] for u in updates]
    return {
        "config": name,
        "updates": updates,
        "references": references,
        "mean_fit_s": round(float(np.mean(fit_s)), 2),
        "median_fit_s": round(float(np.median(fit_s)), 2),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    p.add_argument("--n", type=int, default=12_000, help="transitions collected")
    p.add_argument("--random", type=int, default=1000, help="random steps before SAC learns")
    p.add_argument("--start", type=int, default=800, help="training rows at the first update")
    p.add_argument("--train-freq", type=int, default=250)
    p.add_argument("--max-steps", type=int, default=200, help="gradient steps per scheduled update")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--checkpoints", nargs="+", type=int, default=[1600, 4800, 9600])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="benchmarks/results/model_quality")
    args = p.parse_args()
    th.set_num_threads(1)
    tune_malloc()
    console = Console(width=120)
    out = Path(args.out)
    data = collect(out / "data.npz", args.n, args.random, args.seed)
    episode = np.arange(len(data["obs"])) // 1000
    is_test = episode % 5 == 4
    train = {k: th.as_tensor(v[~is_test], dtype=th.float32) for k, v in data.items()}
    test = {k: th.as_tensor(v[is_test], dtype=th.float32) for k, v in data.items()}
    console.print(
        f"{len(train['obs'])} training rows (in order), {len(test['obs'])} test rows (every 5th episode)"
    )
    path = out / "model_quality.json"
    results: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    for name in args.configs:
        t0 = time.perf_counter()
        results[name] = run_config(name, args, train, test, console)
        results[name]["settings"] = {k: v for k, v in vars(args).items() if k != "configs"}
        results[name]["wall_s"] = round(time.perf_counter() - t0, 1)
        path.write_text(json.dumps(results, indent=1))
    table = Table(
        title="test R^2 of [delta obs, reward]: CPU schedule (last update before a checkpoint) vs converged"
    )
    for col in ("config", "rows", "schedule", "converged", "gap", "velocity s/c", "s per update"):
        table.add_column(col, justify="right")
    for name, res in results.items():
        by_rows = {u["rows"]: u for u in res["updates"]}
        for ref in res["references"]:
            sched = by_rows[ref["rows"]]["test_r2"]
            table.add_row(
                name,
                str(ref["rows"]),
                f"{sched['all']:.3f}",
                f"{ref['test_r2']['all']:.3f}",
                f"{ref['test_r2']['all'] - sched['all']:+.3f}",
                f"{sched['velocity']:.3f}/{ref['test_r2']['velocity']:.3f}",
                f"{res['median_fit_s']:.2f}",
            )
    console.print(table)


if __name__ == "__main__":
    main()
