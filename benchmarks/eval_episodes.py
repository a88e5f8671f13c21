"""Evaluation episodes: SB3's ``model.predict`` vs the sweep's fast deterministic predictor, in one process.

An evaluation cell of the robustness sweep plays deterministic episodes through ``evaluate_policy`` on a
one-env ``DummyVecEnv`` (:func:`sb3_uduc.evaluation.episodes.evaluate_episodes`). This times one episode played
by the model itself (SB3's ``predict``: a mode switch of every module and a ``Normal`` distribution per step)
against the same episode played by :func:`~sb3_uduc.evaluation.episodes.deterministic_predictor`, alternating
in a random order per round on the same env and seed, and checks that both give the same return to the last
digit. The headline is the median of the per-round time ratios fast / SB3 (the VM drifts up to 2x within
seconds). Results: a rich table and ``<out>/eval_episodes.json``.

    python benchmarks/eval_episodes.py --model results/sample_efficiency_v2/walker_stand/models/nll-seed1.zip
    python benchmarks/eval_episodes.py            # an untrained CPU-entry-sized SAC policy (256x256) instead
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch as th
from rich.console import Console
from rich.table import Table
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_uduc.evaluation.episodes import deterministic_predictor, make_eval_env
from sb3_uduc.evaluation.host import code_version, cpu_model


def _load(model_path: str | None, env: Any) -> Any:
    if model_path is None:
        from sb3_uduc.fast_sac.fast_sac import FastSAC

        return FastSAC("MlpPolicy", env, policy_kwargs={"net_arch": [256, 256]}, seed=0, device="cpu")
    from sb3_uduc.evaluation.saved_models import detect_class, load_model

    return load_model(detect_class(model_path), model_path)


def _episode(predictor: Any, env: Any, seed: int) -> tuple[float, float]:
    env.seed(seed)
    start = time.perf_counter()
    rewards, _ = evaluate_policy(
        predictor, env, n_eval_episodes=1, deterministic=True, return_episode_rewards=True, warn=False
    )
    return time.perf_counter() - start, float(rewards[0])  # type: ignore[index]


def main(argv: list[str] | None = None) -> None:
    """Run the comparison and write ``eval_episodes.json``.

    :param argv: command-line arguments (``None``: ``sys.argv``)
    """
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="UDUC/WalkerStand-v0", help="evaluation env ID")
    parser.add_argument(
        "--model", default=None, help="a saved model (.zip); default: an untrained SAC policy"
    )
    parser.add_argument("--rounds", type=int, default=8, help="rounds, one episode of each per round")
    parser.add_argument("--out", default="benchmarks/results", help="output folder")
    args = parser.parse_args(argv)

    th.set_num_threads(1)
    env = make_eval_env(args.env)
    model = _load(args.model, env)
    fast = deterministic_predictor(model)
    if fast is model:
        raise SystemExit(f"{type(model).__name__} has its own predict: the fast predictor does not apply")
    players = {"sb3": model, "fast": fast}
    _episode(fast, env, 0)  # warm-up
    times: dict[str, list[float]] = {"sb3": [], "fast": []}
    ratios: list[float] = []
    rng = random.Random(0)
    for round_ in range(args.rounds):
        order = ["sb3", "fast"]
        rng.shuffle(order)
        got = {name: _episode(players[name], env, 1000 + round_) for name in order}
        if got["sb3"][1] != got["fast"][1]:
            raise SystemExit(f"round {round_}: returns differ: {got}")
        for name in order:
            times[name].append(got[name][0])
        ratios.append(got["fast"][0] / got["sb3"][0])
    env.close()

    ratios_sorted = sorted(ratios)
    q = statistics.quantiles(ratios_sorted, n=4) if len(ratios) >= 2 else [ratios[0]] * 3
    result = {
        "env": args.env,
        "model": args.model or "untrained FastSAC 256x256",
        "rounds": args.rounds,
        "episode_s_median": {name: round(statistics.median(t), 4) for name, t in times.items()},
        "ratio_fast_over_sb3_median": round(statistics.median(ratios), 4),
        "ratio_quartiles": [round(q[0], 4), round(q[2], 4)],
        "same_returns": True,
        "load_avg": os.getloadavg(),
        "code": code_version(),
        "cpu": cpu_model(),
    }
    table = Table(title=f"one {args.env} episode, {args.rounds} rounds")
    table.add_column("player")
    table.add_column("s / episode (median)", justify="right")
    for name in ("sb3", "fast"):
        table.add_row(name, f"{result['episode_s_median'][name]:.3f}")
    console = Console()
    console.print(table)
    console.print(
        f"fast / sb3: median {result['ratio_fast_over_sb3_median']:.3f}, quartiles {result['ratio_quartiles']}"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "eval_episodes.json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
