"""Wall time per env step: each XWithModel against its model-free X, same gradient steps, interleaved.

For every learner (SAC, TD3, TQC, CrossQ; the last two need the ``[contrib]`` extra) both versions are built
from the same entry of the learner's zoo config (default: the CPU-sized ``UDUC/WalkerStand-v0@cpu`` of
``zoo_configs/<learner>_with_model.yml``: 2x256 nets, 10 gradient steps per env step): the model-free X gets
the entry's agent settings with the model options dropped (:func:`sb3_uduc.learners.make_model_free`; for SAC
it is :class:`sb3_uduc.FastSAC`, the same fast SAC update SACWithModel runs), so both do the same gradient steps
and XWithModel additionally trains its ensemble every ``model_train_freq`` steps and rolls out
``rollouts_per_step * model_train_freq`` model transitions. After a
warm-up of ``learning_starts`` random steps each, the two versions train in alternating chunks of ``--chunk``
env steps (one model-update period by default; which goes first alternates), so that the machine's speed drift
falls on both alike; the ratio is reported in total and as the median of the per-chunk ratios, with the
breakdown into gradient updates, model training, model rollouts and the rest (env steps, action selection,
buffer writes). Results: a rich table and ``<out>/model_based_overhead.json``.

    python benchmarks/model_based_overhead.py                       # all learners, some minutes each on a CPU
    python benchmarks/model_based_overhead.py --learners td3 tqc --steps 1500 --learning-starts 500
    python benchmarks/model_based_overhead.py --learners sac --sb3-update   # SAC: both with SB3's SAC.train()
    python benchmarks/model_based_overhead.py --quick               # smoke test (Pendulum, seconds): no numbers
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
from sb3_uduc.learners import LEARNERS, get_learner, normal_action_noise
from sb3_uduc.train.settings import resolve_hyperparams

#: ``--quick``: a smoke test on the Pendulum entries (tiny nets, 1 gradient step per env step).
QUICK = {"env": "Pendulum-v1", "variant": "paper", "steps": 300, "learning_starts": 100, "chunk": 100}


class _TimedTrain:
    """Mixin: accumulate the wall time of ``train()`` in ``timings[update_timing_key]`` (model-free learners)."""

    update_timing_key = "train_s"
    timings: dict[str, float]

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        t0 = time.perf_counter()
        super().train(gradient_steps, batch_size)  # type: ignore[misc]
        self.timings[self.update_timing_key] += time.perf_counter() - t0


def _model_free(name: str, policy: Any, env_id: str, kwargs: dict[str, Any], seed: int, threads: int) -> Any:
    """X built like :func:`sb3_uduc.learners.make_model_free`, with a timed ``train()``.

    :param name: learner name (:data:`sb3_uduc.learners.LEARNERS`)
    :param policy: the policy name of the zoo entry
    :param env_id: the task
    :param kwargs: the zoo entry's keyword arguments (model options are dropped here)
    :param seed: the seed
    :param threads: torch threads
    :return: the model-free learner
    """
    from sb3_uduc.envs import make_env

    learner = get_learner(name)
    if name == "sac":
        from sb3_uduc.fast_sac.fast_sac import FastSAC

        base: Any = FastSAC
        keep = set(FastSAC.valid_kwargs())
        kwargs = {**kwargs, "n_threads": threads}
    else:
        base = learner.model_free_class()
        keep = set(learner.model_free_kwarg_names())
    kwargs = {k: v for k, v in kwargs.items() if k in keep}
    env = make_env(env_id)
    noise = kwargs.pop("exploration_noise", None)
    if noise and kwargs.get("action_noise") is None:
        kwargs["action_noise"] = normal_action_noise(float(noise), env.action_space)
    timed = type(f"Timed{base.__name__}", (_TimedTrain, base), {})
    model = timed(policy, env, seed=seed, device="cpu", **kwargs)
    model.timings = {timed.update_timing_key: 0.0}
    return model


def _make(
    name: str,
    env_id: str,
    variant: str,
    learning_starts: int,
    seed: int,
    threads: int,
    sb3_update: bool = False,
) -> tuple[Any, Any]:
    """``(X, XWithModel)`` from the learner's zoo entry, with the same agent settings and torch threads.

    :param sb3_update: SAC only: both with SB3's own ``SAC.train()`` instead of the fast update
    """
    kwargs, _ = resolve_hyperparams(env_id, None, variant, f"{name}_with_model")
    kwargs["learning_starts"] = learning_starts
    if sb3_update:
        kwargs["fast_update"] = False
    policy = kwargs.pop("policy")
    free = _model_free(name, policy, env_id, kwargs, seed, threads)
    cls = get_learner(name).model_based_class()
    based = cls(policy, env_id, seed=seed, device="cpu", zoo_variant=None, n_threads=threads, **kwargs)
    return free, based


def _run_pair(
    name: str,
    env_id: str,
    variant: str,
    steps: int,
    learning_starts: int,
    seed: int,
    chunk: int,
    threads: int,
    sb3_update: bool = False,
) -> tuple[list[dict[str, Any]], list[float]]:
    """X and XWithModel: a warm-up ``learn(learning_starts)`` each, then the training phase in alternating chunks.

    :return: the two rows and the per-chunk time ratios XWithModel / X
    """
    free, based = _make(name, env_id, variant, learning_starts, seed, threads, sb3_update)
    models = {"free": free, "based": based}
    warmup, before = {}, {}
    for key, model in models.items():
        t0 = time.perf_counter()
        model.learn(learning_starts)
        warmup[key] = time.perf_counter() - t0
        before[key] = dict(model.timings)
    wall = dict.fromkeys(models, 0.0)
    chunk_times: dict[str, list[float]] = {k: [] for k in models}
    done, n_train = 0, steps - learning_starts
    while done < n_train:
        n = min(chunk, n_train - done)
        order = ("free", "based") if len(chunk_times["free"]) % 2 == 0 else ("based", "free")
        for key in order:
            t0 = time.perf_counter()
            models[key].learn(n, reset_num_timesteps=False)
            chunk_times[key].append(time.perf_counter() - t0)
            wall[key] += chunk_times[key][-1]
        done += n
    rows = []
    for key, model in models.items():
        timings = {k: v - before[key].get(k, 0.0) for k, v in model.timings.items()}
        rows.append(
            {
                "learner": name,
                "algo": type(model).__name__.removeprefix("Timed"),
                "model_based": key == "based",
                "warmup_s": warmup[key],
                "train_phase_s": wall[key],
                "ms_per_env_step": 1e3 * wall[key] / max(1, n_train),
                "update_s": timings.get(model.update_timing_key, 0.0),
                "model_train_s": timings.get("model_train_s", 0.0),
                "rollout_s": timings.get("rollout_s", 0.0),
                "rest_s": wall[key] - sum(timings.values()),
                "gradient_steps": int(model._n_updates),
                "model_updates": int(getattr(model, "_n_model_updates", 0)),
                "chunk_s": chunk_times[key],
            }
        )
    ratios = [b / f for b, f in zip(chunk_times["based"], chunk_times["free"], strict=True)]
    return rows, ratios


def _write(
    args: argparse.Namespace, summary: dict[str, Any], runs: list[dict[str, Any]], console: Console
) -> dict[str, Any]:
    """Write ``<out>/model_based_overhead*.json`` with the learners measured so far (after each learner).

    :return: the result written
    """
    result = {
        "env": args.env,
        "variant": args.variant,
        "steps": args.steps,
        "learning_starts": args.learning_starts,
        "seed": args.seed,
        "threads": args.threads,
        "malloc": args.malloc,
        "sb3_update": bool(args.sb3_update),
        "quick": bool(args.quick),
        "load_avg_1min_at_end": os.getloadavg()[0],
        "chunk": args.chunk,
        "summary": summary,
        "runs": runs,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = "model_based_overhead"
    name += "_quick" if args.quick else ""
    name += "_sb3_update" if args.sb3_update else ""
    name += "_malloc_default" if args.malloc == "default" else ""
    name += ".json"
    (out / name).write_text(json.dumps(result, indent=2))
    console.print(f"wrote {out / name}")
    return result


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark (see the module docstring).

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    :return: the result written to the JSON file
    """
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=list(LEARNERS))
    p.add_argument("--env", default="UDUC/WalkerStand-v0")
    p.add_argument("--variant", default="cpu")
    p.add_argument(
        "--steps",
        type=int,
        default=3000,
        help="env steps per learner, the --learning-starts warm-up included",
    )
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--chunk",
        type=int,
        default=250,
        help="env steps per turn: the two versions train in alternating chunks (default: one model update period)",
    )
    p.add_argument(
        "--malloc",
        choices=("tuned", "default"),
        default="tuned",
        help="tuned: sb3_uduc.tune_malloc() first (as the sb3-uduc command-line tools do); default: glibc's own",
    )
    p.add_argument(
        "--sb3-update",
        action="store_true",
        help="sac only: FastSAC and SACWithModel both with SB3's own SAC.train() (default: the fast update)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke test: {QUICK['env']}, {QUICK['steps']} steps (the numbers mean nothing; seconds)",
    )
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args(argv)
    if args.quick:
        args.env, args.variant, args.steps = QUICK["env"], QUICK["variant"], QUICK["steps"]
        args.learning_starts, args.chunk = QUICK["learning_starts"], QUICK["chunk"]
    if args.steps <= args.learning_starts:
        p.error(
            f"--steps ({args.steps}) counts the {args.learning_starts} warm-up steps (--learning-starts) too: "
            "it must be larger, e.g. --steps 3000 --learning-starts 1000 for 2000 timed training steps"
        )
    if args.sb3_update and args.learners != ["sac"]:
        p.error("--sb3-update compares SB3's SAC.train() with the fast update: use it with --learners sac")
    th.set_num_threads(args.threads)
    if args.malloc == "tuned":
        tune_malloc()
    console = Console(width=160)
    learners = []
    for name in args.learners:
        if get_learner(name).available():
            learners.append(name)
        else:
            console.print(
                f"[yellow]skipping {name}: sb3-contrib is not installed (the [contrib] extra)[/yellow]"
            )
    n = args.steps - args.learning_starts
    table = Table(
        title=f"{args.env} ({args.variant}): {n} env steps after {args.learning_starts} random ones"
    )
    for col in ("learner", "wall s", "ms/env step", "updates s", "model train s", "rollouts s", "rest s"):
        table.add_column(col, justify="right")
    for col in ("grad steps", "model upd.", "ratio (chunk median)"):
        table.add_column(col, justify="right")
    summary: dict[str, dict[str, Any]] = {}
    runs: list[dict[str, Any]] = []
    for name in learners:
        rows, chunk_ratios = _run_pair(
            name,
            args.env,
            args.variant,
            args.steps,
            args.learning_starts,
            args.seed,
            args.chunk,
            args.threads,
            args.sb3_update,
        )
        free, based = rows
        ratio = based["train_phase_s"] / free["train_phase_s"]
        median = statistics.median(chunk_ratios)
        summary[name] = {
            "ratio": ratio,
            "chunk_ratio_median": median,
            "chunk_ratio_range": [min(chunk_ratios), max(chunk_ratios)],
            "chunk_ratios": chunk_ratios,
        }
        runs.extend(rows)
        for r in rows:
            table.add_row(
                r["algo"],
                f"{r['train_phase_s']:.1f}",
                f"{r['ms_per_env_step']:.2f}",
                f"{r['update_s']:.1f}",
                f"{r['model_train_s']:.1f}",
                f"{r['rollout_s']:.1f}",
                f"{r['rest_s']:.1f}",
                str(r["gradient_steps"]),
                str(r["model_updates"]),
                f"{ratio:.2f}x ({median:.2f}x)" if r["model_based"] else "",
            )
        _write(args, summary, runs, console)  # a learner's numbers survive a later one's failure
    console.print(table)
    for name, s in summary.items():
        console.print(
            f"{get_learner(name).label}WithModel / {get_learner(name).label}: {s['ratio']:.2f}x per env step in "
            f"total; median over {len(s['chunk_ratios'])} alternating chunks of {args.chunk} steps "
            f"{s['chunk_ratio_median']:.2f}x (range {s['chunk_ratio_range'][0]:.2f}-{s['chunk_ratio_range'][1]:.2f})"
        )
    return _write(args, summary, runs, console)


if __name__ == "__main__":
    main()
