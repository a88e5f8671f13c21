"""CEM-MPC on the cart-pole: the fused ``sequence_returns`` rollout against the step-by-step ``predict`` loop.

Two planners with Table 6's settings (horizon 15, 5 iterations, population 500, 20 particles, B = 9) on the
same physics ensemble, one with ``fused=True`` (the default) and one with ``fused=False``, in one process and
one torch thread. Each round times ``--plans`` control steps (``plan``) of each, in alternating order, then
(``--episodes``) one 100-step nominal episode of each through ``evaluate_policy`` (what an evaluation
cell of the cart-pole studies runs). The headline is the median of the per-round ratios (the VM drifts up to 2x within
seconds); the load average is printed beside it.

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/cem_rollout.py [--rounds 10] [--plans 5] [--episodes 2] \\
        [--json benchmarks/results/cem_rollout.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from typing import Any

import numpy as np
import torch


def _planners(seed: int) -> tuple[Any, Any, Any]:
    from sb3_uduc.control.cem import CEMPlanner
    from sb3_uduc.control.physics_ensemble import CartpolePhysicsEnsemble
    from sb3_uduc.experiments.cartpole.config import StudyConfig

    cfg = StudyConfig()
    model = CartpolePhysicsEnsemble(np.linspace(0.05, 0.3, 9), np.linspace(0.8, 1.2, 9), learnable=False)
    fused = cfg.planner(model, seed)
    kwargs = {
        k: getattr(fused, k) for k in ("horizon", "iterations", "population", "particles", "elite_ratio")
    }
    loop = CEMPlanner(
        model, termination_fn=fused.termination_fn, use_target=True, seed=seed, fused=False, **kwargs
    )
    assert fused._fused and not loop._fused
    return cfg, fused, loop


def _episode_seconds(cfg: Any, planner: Any, seed: int) -> float:
    """Wall time of one nominal 100-step episode run by ``evaluate_policy``, as a study cell runs it."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_uduc.envs.cartpole import CartpoleBalanceEnv

    env = DummyVecEnv([lambda: Monitor(CartpoleBalanceEnv.make(cfg.episode_steps, noise_std=cfg.noise_std))])
    env.seed(seed)
    planner.reset()
    start = time.perf_counter()
    evaluate_policy(planner, env, n_eval_episodes=1)
    seconds = time.perf_counter() - start
    env.close()
    return seconds


def main() -> None:
    """Run the benchmark and print (and optionally save) its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=10, help="alternating rounds of plan() calls")
    parser.add_argument("--plans", type=int, default=5, help="plan() calls per planner and round")
    parser.add_argument(
        "--episodes", type=int, default=2, help="rounds of one 100-step episode each (0: none)"
    )
    parser.add_argument("--json", default=None, help="write the results to this JSON file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg, fused, loop = _planners(seed=0)
    obs = np.array([0.01, 0.02, 0.03, -0.02], dtype=np.float32)
    fused.plan(obs), loop.plan(obs)  # warm-up
    load_start = os.getloadavg()[0]
    times: dict[str, list[float]] = {"loop": [], "fused": []}
    order = ["loop", "fused"]
    for _ in range(args.rounds):
        for name in order:
            planner = fused if name == "fused" else loop
            start = time.perf_counter()
            for _ in range(args.plans):
                planner.plan(obs)
            times[name].append((time.perf_counter() - start) / args.plans)
        order.reverse()
    plan_ratios = np.array(times["loop"]) / np.array(times["fused"])
    ep: dict[str, list[float]] = {"loop": [], "fused": []}
    for r in range(args.episodes):
        for name in ("loop", "fused") if r % 2 == 0 else ("fused", "loop"):
            ep[name].append(_episode_seconds(cfg, fused if name == "fused" else loop, seed=r))
    load_end = os.getloadavg()[0]
    result: dict[str, Any] = {
        "plan_ms": {k: float(np.median(v) * 1e3) for k, v in times.items()},
        "plan_ratio_median": float(np.median(plan_ratios)),
        "plan_ratio_quartiles": [float(q) for q in np.quantile(plan_ratios, [0.25, 0.75])],
        "episode_s": {k: [round(x, 2) for x in v] for k, v in ep.items()},
        "episode_ratio_median": float(np.median(np.array(ep["loop"]) / np.array(ep["fused"])))
        if args.episodes
        else None,
        "load_average": [round(load_start, 2), round(load_end, 2)],
        "rounds": args.rounds,
        "plans": args.plans,
        "torch": torch.__version__,
        "cpu": platform.processor() or platform.machine(),
    }
    print("| path | ms per control step (median) |")
    print("| --- | --- |")
    for k, v in result["plan_ms"].items():
        print(f"| {k} | {v:.1f} |")
    q1, q3 = result["plan_ratio_quartiles"]
    print(
        f"median per-round ratio loop/fused: {result['plan_ratio_median']:.2f}x (quartiles {q1:.2f}-{q3:.2f})"
    )
    if args.episodes:
        print(
            f"100-step episodes: loop {ep['loop']} s, fused {ep['fused']} s; ratio {result['episode_ratio_median']:.2f}x"
        )
    print(f"load average {load_start:.2f} -> {load_end:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")


if __name__ == "__main__":
    main()
