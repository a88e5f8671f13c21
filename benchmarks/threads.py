"""Torch threads on a CPU: ``learn()`` of the CPU entry with 1 thread vs torch's default, alternated in one process.

Each round builds ``SACWithModel("UDUC/WalkerStand-v0", zoo_variant="cpu")`` (same seed) twice and times
``learn(--steps)`` once with ``n_threads=1`` and once with ``n_threads=<torch's default>`` (the number of
cores), in alternating order; it prints the per-round ratio and writes ``--out`` (JSON) with the median and
the load average seen before and after.

    python benchmarks/threads.py --rounds 3 --steps 1100
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch as th

from sb3_uduc import tune_malloc
from sb3_uduc.sac_with_model import SACWithModel


def timed_learn(n_threads: int, steps: int, seed: int) -> float:
    """Wall seconds of ``learn(steps)`` of the walker CPU entry with ``n_threads`` torch threads.

    :param n_threads: threads inside ``learn()``
    :param steps: env steps
    :param seed: training seed
    :return: seconds
    """
    model = SACWithModel(
        "UDUC/WalkerStand-v0", zoo_variant="cpu", seed=seed, device="cpu", n_threads=n_threads
    )
    t0 = time.perf_counter()
    model.learn(steps, progress_bar=False)
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=1100, help="env steps per learn() (learning_starts is 1000)")
    p.add_argument("--out", default="benchmarks/results/threads.json")
    args = p.parse_args()
    tune_malloc()
    default = int(th.get_num_threads())
    load_before = os.getloadavg()
    rows = []
    for r in range(args.rounds):
        order = [1, default] if r % 2 == 0 else [default, 1]
        times = {n: timed_learn(n, args.steps, seed=r) for n in order}
        ratio = times[default] / times[1]
        rows.append({"round": r, "one_thread_s": round(times[1], 2), "default_s": round(times[default], 2)})
        print(
            f"round {r}: 1 thread {times[1]:.1f} s, {default} threads {times[default]:.1f} s, ratio {ratio:.2f}"
        )
    ratios = [row["default_s"] / row["one_thread_s"] for row in rows]
    result = {
        "steps": args.steps,
        "default_threads": default,
        "cpu_count": os.cpu_count(),
        "rounds": rows,
        "median_ratio_default_over_one": round(float(np.median(ratios)), 2),
        "load_avg_before": [round(x, 2) for x in load_before],
        "load_avg_after": [round(x, 2) for x in os.getloadavg()],
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
