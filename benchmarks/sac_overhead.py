"""Wall time per env step: SACWithModel vs SAC with the same gradient steps, on the same task, in one run.

Both learners use the SAC settings of the zoo entry (default: the CPU-sized ``UDUC/WalkerStand-v0@cpu``: 2x256
nets, 10 gradient steps per env step) and the same SAC update (:class:`sb3_uduc.FastSAC` for SAC, SACWithModel's
default ``fast_update``; ``--sb3-update`` uses SB3's ``SAC.train()`` in both); SACWithModel additionally trains its ensemble every ``model_train_freq``
steps and rolls out ``rollouts_per_step * model_train_freq`` model transitions. The breakdown splits the wall
time into SAC updates, model training, model rollouts and the rest (env steps, action selection, buffer
writes). After a warm-up of ``learning_starts`` random steps each, the two learners train in alternating chunks
of ``--chunk`` env steps (one model-update period by default), so that the VM's speed drift falls on both alike;
the ratio is reported in total and as the median of the per-chunk ratios. Results: a rich table and
``<out>/sac_overhead.json``.

    python benchmarks/sac_overhead.py                      # a few minutes on 2 (shared) cores
    python benchmarks/sac_overhead.py --steps 1500 --learning-starts 500
    python benchmarks/sac_overhead.py --malloc default     # without sb3_uduc.tune_malloc()
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")
from pathlib import Path
from typing import Any

import torch as th
from rich.console import Console
from rich.table import Table

from sb3_uduc.allocator import tune_malloc
from sb3_uduc.fast_sac.fast_sac import FastSAC
from sb3_uduc.sac_with_model import SACWithModel
from sb3_uduc.train.settings import resolve_hyperparams


class TimedSAC(FastSAC):
    """FastSAC (SB3's SAC, fast update) that accumulates the wall time of its ``train()`` calls."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.timings = {"sac_train_s": 0.0}

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        t0 = time.perf_counter()
        super().train(gradient_steps, batch_size)
        self.timings["sac_train_s"] += time.perf_counter() - t0


def _make(algo: str, env_id: str, variant: str, learning_starts: int, seed: int, fast: bool = True) -> Any:
    kwargs, _ = resolve_hyperparams(env_id, None, variant, "sac_with_model")
    kwargs["learning_starts"] = learning_starts
    policy = kwargs.pop("policy")
    if algo == "SAC":
        keep = set(FastSAC.valid_kwargs())
        kwargs = {k: v for k, v in kwargs.items() if k in keep}
        return TimedSAC(policy, env_id, seed=seed, device="cpu", fast_update=fast, **kwargs)
    return SACWithModel(policy, env_id, seed=seed, device="cpu", zoo_variant=None, fast_update=fast, **kwargs)


def _run_interleaved(
    env_id: str, variant: str, steps: int, learning_starts: int, seed: int, chunk: int, fast: bool = True
) -> tuple[list[dict[str, Any]], list[float]]:
    """Both learners: a warm-up ``learn(learning_starts)`` each, then the training phase in chunks of ``chunk``
    env steps, SAC and SACWithModel taking turns (which goes first alternates), so that the VM's speed drift
    falls on both alike. Returns the per-learner rows and the per-chunk time ratios SACWithModel / SAC."""
    algos = ("SAC", "SACWithModel")
    models = {a: _make(a, env_id, variant, learning_starts, seed, fast) for a in algos}
    warmup, before = {}, {}
    for a, model in models.items():
        t0 = time.perf_counter()
        model.learn(learning_starts)
        warmup[a] = time.perf_counter() - t0
        before[a] = dict(model.timings)
    wall = dict.fromkeys(algos, 0.0)
    chunk_times: dict[str, list[float]] = {a: [] for a in algos}
    done = 0
    while done < steps - learning_starts:
        n = min(chunk, steps - learning_starts - done)
        order = algos if len(chunk_times["SAC"]) % 2 == 0 else algos[::-1]
        for a in order:
            t0 = time.perf_counter()
            models[a].learn(n, reset_num_timesteps=False)
            chunk_times[a].append(time.perf_counter() - t0)
            wall[a] += chunk_times[a][-1]
        done += n
    rows = []
    n_train = steps - learning_starts
    for a, model in models.items():
        timings = {k: v - before[a].get(k, 0.0) for k, v in model.timings.items()}
        rows.append(
            {
                "algo": a,
                "warmup_s": warmup[a],
                "train_phase_s": wall[a],
                "ms_per_env_step": 1e3 * wall[a] / n_train,
                "sac_train_s": timings.get("sac_train_s", 0.0),
                "model_train_s": timings.get("model_train_s", 0.0),
                "rollout_s": timings.get("rollout_s", 0.0),
                "rest_s": wall[a] - sum(timings.values()),
                "gradient_steps": int(model._n_updates),
                "model_updates": int(getattr(model, "_n_model_updates", 0)),
                "chunk_s": chunk_times[a],
            }
        )
    ratios = [m / s for m, s in zip(chunk_times["SACWithModel"], chunk_times["SAC"], strict=True)]
    return rows, ratios


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="UDUC/WalkerStand-v0")
    p.add_argument("--variant", default="cpu")
    p.add_argument("--steps", type=int, default=3000, help="env steps per learner")
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--chunk",
        type=int,
        default=250,
        help="env steps per turn: the learners train in alternating chunks (default: one model update period)",
    )
    p.add_argument(
        "--malloc",
        choices=("tuned", "default"),
        default="tuned",
        help="tuned: sb3_uduc.tune_malloc() first (as the sb3-uduc command-line tools do); default: glibc's own",
    )
    p.add_argument("--sb3-update", action="store_true", help="both learners with SB3's own SAC.train()")
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args()
    th.set_num_threads(args.threads)
    if args.malloc == "tuned":
        tune_malloc()
    rows, chunk_ratios = _run_interleaved(
        args.env, args.variant, args.steps, args.learning_starts, args.seed, args.chunk, not args.sb3_update
    )
    sac, swm = rows
    ratio = swm["train_phase_s"] / sac["train_phase_s"]
    chunk_median = statistics.median(chunk_ratios)
    n = args.steps - args.learning_starts
    table = Table(
        title=f"{args.env} ({args.variant}): {n} env steps after {args.learning_starts} random ones"
    )
    for col in ("learner", "wall s", "ms/env step", "SAC updates s", "model train s", "rollouts s", "rest s"):
        table.add_column(col, justify="right")
    table.add_column("grad steps", justify="right")
    table.add_column("model upd.", justify="right")
    for r in rows:
        table.add_row(
            r["algo"],
            f"{r['train_phase_s']:.1f}",
            f"{r['ms_per_env_step']:.2f}",
            f"{r['sac_train_s']:.1f}",
            f"{r['model_train_s']:.1f}",
            f"{r['rollout_s']:.1f}",
            f"{r['rest_s']:.1f}",
            str(r["gradient_steps"]),
            str(r["model_updates"]),
        )
    console = Console(width=150)
    console.print(table)
    console.print(
        f"SACWithModel / SAC wall time per env step (training phase): {ratio:.2f}x in total; median over the "
        f"{len(chunk_ratios)} alternating chunks of {args.chunk} steps: {chunk_median:.2f}x "
        f"(range {min(chunk_ratios):.2f}-{max(chunk_ratios):.2f})"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "env": args.env,
        "variant": args.variant,
        "steps": args.steps,
        "learning_starts": args.learning_starts,
        "seed": args.seed,
        "threads": args.threads,
        "malloc": args.malloc,
        "load_avg_1min_at_end": os.getloadavg()[0],
        "chunk": args.chunk,
        "ratio": ratio,
        "chunk_ratio_median": chunk_median,
        "chunk_ratios": chunk_ratios,
        "runs": rows,
    }
    name = "sac_overhead.json" if args.malloc == "tuned" else "sac_overhead_malloc_default.json"
    (out / name).write_text(json.dumps(result, indent=2))
    console.print(f"wrote {out / name}")


if __name__ == "__main__":
    main()
