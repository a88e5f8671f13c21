"""Cost of the learner candidates per SAC gradient step: LayerNorm and ``actor_update_interval``, in one process.

Each variant trains its own copy of a walker-sized SAC (obs 24, act 6, ``--net`` hidden layers, batch 256,
random transitions) with :func:`sb3_uduc.fast_sac.fast_sac_train`; each round times one
``train(--steps-per-round)`` call of every variant in a random order, and the headline is the median over rounds
of each variant's time relative to ``base`` in the same round (the VM drifts up to 2x within seconds).

    python benchmarks/sac_update_variants.py          # ~2 minutes
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from rich.console import Console
from rich.table import Table
from sac_update import RandomBoxEnv  # benchmarks/ is the script's folder
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from sb3_uduc.allocator import tune_malloc
from sb3_uduc.fast_sac.support import supports_fast_update
from sb3_uduc.fast_sac.update import fast_sac_train
from sb3_uduc.policies import SACPolicy

#: variant -> (policy_kwargs additions, actor_update_interval)
VARIANTS: dict[str, tuple[dict[str, Any], int]] = {
    "base": ({}, 1),
    "ln-critic": ({"critic_layer_norm": True}, 1),
    "ln-both": ({"critic_layer_norm": True, "actor_layer_norm": True}, 1),
    "actor4": ({}, 4),
    "ln-both-actor4": ({"critic_layer_norm": True, "actor_layer_norm": True}, 4),
}


def make(net: list[int], extra: dict[str, Any], interval: int, buffer_size: int = 20_000) -> SAC:
    """A SAC whose buffer holds random transitions.

    :param net: hidden sizes
    :param extra: LayerNorm keys
    :param interval: actor_update_interval
    :param buffer_size: transitions
    :return: the model
    """
    model = SAC(
        SACPolicy,
        RandomBoxEnv(24, 6),
        buffer_size=buffer_size,
        learning_starts=0,
        device="cpu",
        seed=0,
        policy_kwargs={"net_arch": net, **extra},
    )
    model.actor_update_interval = interval  # type: ignore[attr-defined]
    model.set_logger(configure(None, [""]))
    rng = np.random.default_rng(0)
    buffer = model.replay_buffer
    assert buffer is not None
    for _ in range(buffer_size):
        buffer.add(
            rng.normal(size=(1, 24)).astype(np.float32),
            rng.normal(size=(1, 24)).astype(np.float32),
            rng.uniform(-1, 1, size=(1, 6)).astype(np.float32),
            rng.normal(size=(1,)).astype(np.float32),
            np.array([False]),
            [{}],
        )
    assert supports_fast_update(model)[0]
    return model


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=20)
    p.add_argument("--steps-per-round", type=int, default=100)
    p.add_argument("--net", default="256,256")
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args()
    th.set_num_threads(1)
    tune_malloc()
    net = [int(x) for x in args.net.split(",")]
    models = {name: make(net, extra, k) for name, (extra, k) in VARIANTS.items()}
    rng = random.Random(0)
    rounds: list[dict[str, float]] = []
    for r in range(args.rounds + 1):
        names = list(models)
        rng.shuffle(names)
        seconds = {}
        for name in names:
            t0 = time.perf_counter()
            fast_sac_train(models[name], args.steps_per_round, 256)
            seconds[name] = time.perf_counter() - t0
        if r > 0:
            rounds.append({**seconds, "load_1min": os.getloadavg()[0]})
    table = Table(title=f"fast SAC update, {args.net}, batch 256, one thread ({args.rounds} rounds)")
    for col in ("variant", "ms / update (median)", "time vs base (median of per-round ratios)", "quartiles"):
        table.add_column(col, justify="right")
    summary = {}
    for name in VARIANTS:
        ms = statistics.median(x[name] for x in rounds) / args.steps_per_round * 1e3
        ratios = sorted(x[name] / x["base"] for x in rounds)
        q = statistics.quantiles(ratios, n=4)
        summary[name] = {"ms_per_update": round(ms, 3), "ratio_median": round(statistics.median(ratios), 3),
                         "ratio_q25": round(q[0], 3), "ratio_q75": round(q[2], 3)}  # fmt: skip
        table.add_row(name, f"{ms:.2f}", f"{statistics.median(ratios):.2f}", f"{q[0]:.2f}-{q[2]:.2f}")
    Console().print(table)
    loads = [x["load_1min"] for x in rounds]
    out = Path(args.out) / "sac_update_variants.json"
    out.write_text(
        json.dumps(
            {
                "settings": vars(args),
                "summary": summary,
                "load_1min": [min(loads), max(loads)],
                "rounds": rounds,
            },
            indent=1,
        )
    )
    print(f"load average {min(loads):.2f}-{max(loads):.2f}; written {out}")


if __name__ == "__main__":
    main()
