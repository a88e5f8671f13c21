"""SAC update speed: SB3's ``SAC.train()`` vs :func:`sb3_uduc.fast_sac.fast_sac_train`, in one process.

Both implementations train their own copy of the same model (MlpPolicy, ``--net`` hidden layers, batch
``--batch-size``, walker-sized spaces: obs 24, act 6) from a replay buffer pre-filled with random transitions,
on one torch thread. After a warm-up, each of ``--rounds`` rounds times one ``train(--steps-per-round)`` call of
each implementation, in a random order per round. Because the VM's speed drifts (up to 2x within seconds), only
the ratio within a round is meaningful: the headline number is the median of the per-round time ratios
SB3 / fast. Before timing, a short seeded run from identical weights checks that the two still agree
(maximum parameter difference). Results: a rich table and ``<out>/sac_update.json``.

    python benchmarks/sac_update.py                         # ~1-2 minutes on 2 (shared) cores
    python benchmarks/sac_update.py --rounds 60 --steps-per-round 50
    python benchmarks/sac_update.py --net 64,64 --batch-size 100
    python benchmarks/sac_update.py --malloc default        # without sb3_uduc.tune_malloc()
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import random
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from rich.console import Console
from rich.table import Table
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from sb3_uduc.allocator import tune_malloc
from sb3_uduc.fast_sac.update import fast_sac_train


class RandomBoxEnv(gym.Env):
    """An env with the given Box spaces; it is never stepped (the replay buffer is filled directly)."""

    def __init__(self, obs_dim: int, act_dim: int) -> None:
        self.obs_dim = obs_dim
        self.observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.zeros(self.obs_dim, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros(self.obs_dim, np.float32), 0.0, False, False, {}


def make_model(
    net: list[int], obs_dim: int, act_dim: int, buffer_size: int, seed: int, device: str = "cpu"
) -> SAC:
    """A SAC model whose replay buffer holds ``buffer_size`` random transitions.

    :param net: hidden layer sizes of the actor and the critics
    :param obs_dim: observation dimension
    :param act_dim: action dimension
    :param buffer_size: number of transitions
    :param seed: seed of the model and of the transitions
    :param device: torch device of the model and of its replay buffer
    :return: the model
    """
    model = SAC(
        "MlpPolicy",
        RandomBoxEnv(obs_dim, act_dim),
        buffer_size=buffer_size,
        learning_starts=0,
        device=device,
        seed=seed,
        policy_kwargs={"net_arch": net},
    )
    model.set_logger(configure(None, [""]))
    rng = np.random.default_rng(seed)
    buffer = model.replay_buffer
    assert buffer is not None
    for _ in range(buffer_size):
        buffer.add(
            rng.normal(size=(1, obs_dim)).astype(np.float32),
            rng.normal(size=(1, obs_dim)).astype(np.float32),
            rng.uniform(-1, 1, size=(1, act_dim)).astype(np.float32),
            rng.normal(size=(1,)).astype(np.float32),
            np.array([rng.random() < 0.05]),
            [{}],
        )
    return model


def sb3_train(model: SAC, steps: int, batch_size: int) -> None:
    """SB3's own update.

    :param model: the model
    :param steps: gradient steps
    :param batch_size: minibatch size
    """
    SAC.train(model, steps, batch_size)


IMPLEMENTATIONS = {"sb3": sb3_train, "fast": fast_sac_train}


def check_agreement(model: SAC, steps: int, batch_size: int, seed: int) -> float:
    """Train two copies of ``model`` with the same seeds, one per implementation.

    :param model: the model to copy (left unchanged)
    :param steps: gradient steps
    :param batch_size: minibatch size
    :param seed: torch and numpy seed
    :return: the largest absolute difference between their policy parameters afterwards
    """
    copies = {}
    for name, train in IMPLEMENTATIONS.items():
        copies[name] = copy.deepcopy(model)
        np.random.seed(seed)
        th.manual_seed(seed)
        train(copies[name], steps, batch_size)
    pairs = zip(copies["sb3"].policy.parameters(), copies["fast"].policy.parameters(), strict=True)
    with th.no_grad():
        return max(float((a - b).abs().max()) for a, b in pairs)


def _sync(device: th.device) -> None:
    """Wait for the device's queued kernels (CUDA runs them asynchronously; a no-op on the CPU)."""
    if device.type == "cuda":
        th.cuda.synchronize(device)


def run_rounds(model: SAC, rounds: int, steps: int, batch_size: int, seed: int) -> list[dict[str, Any]]:
    """Time ``rounds`` alternating rounds on one model copy per implementation.

    :param model: the model to copy
    :param rounds: number of timed rounds (after one untimed warm-up round)
    :param steps: gradient steps per implementation per round
    :param batch_size: minibatch size
    :param seed: seed of the per-round order
    :return: per round, the seconds of each implementation, which one went first and the 1-minute load average
    """
    models = {name: copy.deepcopy(model) for name in IMPLEMENTATIONS}
    order_rng = random.Random(seed)
    results: list[dict[str, Any]] = []
    for r in range(rounds + 1):
        names = list(IMPLEMENTATIONS)
        order_rng.shuffle(names)
        seconds = {}
        for name in names:
            _sync(model.device)
            t0 = time.perf_counter()
            IMPLEMENTATIONS[name](models[name], steps, batch_size)
            _sync(model.device)
            seconds[name] = time.perf_counter() - t0
        if r > 0:  # round 0 warms up (allocator, fused-Adam switch, caches)
            results.append({**seconds, "first": names[0], "load_1min": os.getloadavg()[0]})
    return results


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=30, help="timed rounds")
    p.add_argument(
        "--steps-per-round", type=int, default=100, help="gradient steps per implementation per round"
    )
    p.add_argument("--net", default="256,256", help="hidden layer sizes, comma-separated (default: 256,256)")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--obs-dim", type=int, default=24)
    p.add_argument("--act-dim", type=int, default=6)
    p.add_argument("--buffer-size", type=int, default=20_000, help="random transitions in the replay buffer")
    p.add_argument(
        "--check-steps", type=int, default=20, help="seeded steps of the agreement check (0: skip)"
    )
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--malloc",
        choices=("tuned", "default"),
        default="tuned",
        help="tuned: sb3_uduc.tune_malloc() first (as the sb3-uduc command-line tools do); default: glibc's own",
    )
    p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda (default: cpu)")
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args()
    if th.device(args.device).type == "cuda" and not th.cuda.is_available():
        p.error(f"--device {args.device}: torch {th.__version__} sees no CUDA device; valid here: cpu")
    th.set_num_threads(args.threads)
    if args.malloc == "tuned":
        tune_malloc()
    net = [int(n) for n in args.net.split(",") if n.strip()]
    load_start = os.getloadavg()

    model = make_model(net, args.obs_dim, args.act_dim, args.buffer_size, args.seed, args.device)
    max_diff = (
        check_agreement(model, args.check_steps, args.batch_size, args.seed) if args.check_steps > 0 else None
    )
    rounds = run_rounds(model, args.rounds, args.steps_per_round, args.batch_size, args.seed)
    load_end = os.getloadavg()

    steps = args.steps_per_round
    ratios = [r["sb3"] / r["fast"] for r in rounds]
    ups = {name: [steps / r[name] for r in rounds] for name in IMPLEMENTATIONS}
    summary = {
        name: {
            "updates_per_s_median": statistics.median(values),
            "updates_per_s_min": min(values),
            "updates_per_s_max": max(values),
            "ms_per_update_median": 1e3 / statistics.median(values),
        }
        for name, values in ups.items()
    }
    ratio_median = statistics.median(ratios)
    quartiles = statistics.quantiles(ratios, n=4) if len(ratios) >= 2 else [ratio_median] * 3

    console = Console(width=120)
    table = Table(
        title=(
            f"SAC update, net {net}, batch {args.batch_size}, obs {args.obs_dim}, act {args.act_dim}, "
            f"{args.threads} thread(s), {args.device}: {args.rounds} rounds x {steps} steps"
        )
    )
    for col in ("implementation", "updates/s (median)", "min", "max", "ms/update"):
        table.add_column(col, justify="right")
    for name, s in summary.items():
        table.add_row(
            name,
            f"{s['updates_per_s_median']:.1f}",
            f"{s['updates_per_s_min']:.1f}",
            f"{s['updates_per_s_max']:.1f}",
            f"{s['ms_per_update_median']:.2f}",
        )
    console.print(table)
    console.print(
        f"speed-up fast / sb3, median of the {len(ratios)} per-round ratios: [bold]{ratio_median:.2f}x[/bold] "
        f"(quartiles {quartiles[0]:.2f}-{quartiles[2]:.2f}, range {min(ratios):.2f}-{max(ratios):.2f})"
    )
    console.print(
        f"load average (1/5/15 min): start {'/'.join(f'{x:.2f}' for x in load_start)}, "
        f"end {'/'.join(f'{x:.2f}' for x in load_end)}"
    )
    if max_diff is not None:
        console.print(
            f"agreement: max |param difference| after {args.check_steps} seeded steps: {max_diff:.2e}"
        )

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "net": net,
        "batch_size": args.batch_size,
        "obs_dim": args.obs_dim,
        "act_dim": args.act_dim,
        "buffer_size": args.buffer_size,
        "threads": args.threads,
        "device": args.device,
        "device_name": th.cuda.get_device_name(args.device)
        if th.device(args.device).type == "cuda"
        else "cpu",
        "malloc": args.malloc,
        "rounds": args.rounds,
        "steps_per_round": steps,
        "seed": args.seed,
        "torch": th.__version__,
        "load_avg_start": list(load_start),
        "load_avg_end": list(load_end),
        "ratio_median": ratio_median,
        "ratio_quartiles": [quartiles[0], quartiles[2]],
        "ratio_min": min(ratios),
        "ratio_max": max(ratios),
        "summary": summary,
        "agreement_check_steps": args.check_steps,
        "agreement_max_param_diff": max_diff,
        "per_round": [{**r, "ratio": ratio} for r, ratio in zip(rounds, ratios, strict=True)],
    }
    path = out / (
        "sac_update.json" if args.device == "cpu" else f"sac_update_{th.device(args.device).type}.json"
    )
    path.write_text(json.dumps(result, indent=2))
    console.print(f"wrote {path}")


if __name__ == "__main__":
    main()
