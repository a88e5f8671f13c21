"""Env steps per second of each base task: raw dm_control vs the suite's wrapped gymnasium env.

The wrapped env is what training uses: ``sb3_uduc.make_env(id)`` (gymnasium.make: TimeLimit, OrderEnforcing,
PassiveEnvChecker) around ``DMControlEnv`` (shimmy's DmControlCompatibilityV0 + float32 flattening).
Cart-pole has no dm_control counterpart: its "raw" column is the bare ``CartpoleBalanceEnv``.

Usage::

    MUJOCO_GL=egl .venv/bin/python benchmarks/envs.py [--steps 3000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def _time_steps(step: Callable[[np.ndarray], bool], reset: Callable[[], None], actions: np.ndarray) -> float:
    reset()
    start = time.perf_counter()
    for a in actions:
        if step(a):
            reset()
    return len(actions) / (time.perf_counter() - start)


def bench_task(name: str, n_steps: int, seed: int = 0, repeats: int = 3) -> dict[str, Any]:
    """Steps/s of one task, raw vs wrapped (best of ``repeats``, same random actions, resets at episode end).

    :param name: task base name, e.g. ``"WalkerWalk"``
    :param n_steps: steps per timing
    :param seed: action / reset seed
    :param repeats: timings per variant (the best is kept; the machine is shared)
    :return: ``{"task", "raw_steps_per_s", "wrapped_steps_per_s", "ratio"}``
    """
    import sb3_uduc
    from sb3_uduc.envs import TASKS

    spec = TASKS[name]
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(n_steps, spec.act_dim)).astype(np.float32)
    wrapped = sb3_uduc.make_env(spec.base_id)

    def w_step(a: np.ndarray) -> bool:
        _, _, terminated, truncated, _ = wrapped.step(a)
        return bool(terminated or truncated)

    if spec.domain == "cartpole":
        from sb3_uduc.envs.cartpole import CartpoleBalanceEnv

        raw_env = CartpoleBalanceEnv()
        raw_actions = actions
        steps = {"t": 0}

        def r_reset() -> None:
            raw_env.reset(seed=seed)
            steps["t"] = 0

        def r_step(a: np.ndarray) -> bool:
            _, _, terminated, _, _ = raw_env.step(a)
            steps["t"] += 1
            return bool(terminated) or steps["t"] >= spec.max_episode_steps

    else:
        from dm_control import suite

        raw_dm = suite.load(spec.domain, spec.task, task_kwargs={"random": seed})
        raw_actions = actions.astype(np.float64)  # dm_control's action dtype, converted outside the timing

        def r_reset() -> None:
            raw_dm.reset()

        def r_step(a: np.ndarray) -> bool:
            return raw_dm.step(a).last()

    raw = max(_time_steps(r_step, r_reset, raw_actions) for _ in range(repeats))
    ours = max(
        _time_steps(w_step, lambda: wrapped.reset(seed=seed) and None, actions) for _ in range(repeats)
    )
    wrapped.close()
    return {"task": spec.base_id, "raw_steps_per_s": raw, "wrapped_steps_per_s": ours, "ratio": ours / raw}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a markdown table.

    :param argv: command-line arguments
    :return: exit code
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="steps per timing (default 3000)")
    parser.add_argument("--repeats", type=int, default=3, help="timings per variant, best kept (default 3)")
    parser.add_argument("--tasks", nargs="*", default=None, help="task base names (default: all)")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args(argv)

    from sb3_uduc.envs import TASKS

    rows = []
    for name in args.tasks or list(TASKS):
        rows.append(bench_task(name, args.steps, repeats=args.repeats))
        print(f"  {rows[-1]['task']}: done", flush=True)
    print("\n| task | raw steps/s | wrapped steps/s | wrapped / raw |")
    print("|---|---:|---:|---:|")
    for r in rows:
        print(
            f"| `{r['task']}` | {r['raw_steps_per_s']:,.0f} | {r['wrapped_steps_per_s']:,.0f} | {r['ratio']:.2f} |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    raise SystemExit(main())
