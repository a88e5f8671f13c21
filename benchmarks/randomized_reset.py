"""Added reset cost of domain randomization (``make_env(id, randomize=...)``) and memory of its patch cache.

For each configuration, a randomized env and the fixed (nominal-base) env are reset alternately in one
process, after a warm-up that fills the patch cache; each reset is timed with ``perf_counter`` and classified
as a cache hit/no lookup or a miss (the patch cache's miss counter moved). Reported: medians (and p90) of the
fixed reset, of the randomized reset on hits and on misses, and the added cost = randomized - fixed.
"exact" configurations (``resolution=0``) compile a small model at every reset: their misses are the price of
continuous geometry values. Memory: bytes per cache entry (numpy data) and the ``tracemalloc`` growth while
filling the cache with that many entries, projected to the default maximum size.

Usage (one thread; the machine may be shared, so compare the two columns of one row, not across runs)::

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python benchmarks/randomized_reset.py \\
        [--resets 1000] [--warmup 1500] [--json benchmarks/results/randomized_reset.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import tracemalloc
from typing import Any

import numpy as np

CONFIGS: list[dict[str, Any]] = [
    {
        "name": "walker_stand thigh+damping(log)+friction",
        "env_id": "UDUC/WalkerStand-v0",
        "randomize": {
            "thigh_length": (0.15, 0.4),
            "joint_damping": (1.0, 10.0, "log"),
            "friction": (0.3, 1.5),
        },
    },
    {
        "name": "walker_stand damping(log)+friction (in place only)",
        "env_id": "UDUC/WalkerStand-v0",
        "randomize": {"joint_damping": (0.1, 10.0, "log"), "friction": (0.01, 2.0)},
    },
    {
        "name": "walker_walk thigh+torso (2-D grid > cache)",
        "env_id": "UDUC/WalkerWalk-v0",
        "randomize": {"thigh": (0.15, 0.4), "torso": (0.2, 0.5)},
    },
    {
        "name": "walker_walk thigh+torso, resolution 0.01 (806 cells)",
        "env_id": "UDUC/WalkerWalk-v0",
        "randomize": {"thigh": (0.15, 0.4), "torso": (0.2, 0.5)},
        "resolution": 0.01,
        "warmup": 8000,
    },
    {
        "name": "walker_stand thigh exact (resolution=0)",
        "env_id": "UDUC/WalkerStand-v0",
        "randomize": {"thigh": (0.15, 0.4)},
        "resolution": 0.0,
    },
    {
        "name": "humanoid_walk head+damping+friction",
        "env_id": "UDUC/HumanoidWalk-v0",
        "randomize": {"head_size": (0.05, 0.15), "damping": (0.05, 1.2), "friction": (0.5, 2.0)},
    },
    {
        "name": "humanoid_walk head exact (resolution=0)",
        "env_id": "UDUC/HumanoidWalk-v0",
        "randomize": {"head_size": (0.05, 0.15)},
        "resolution": 0.0,
    },
    {
        "name": "cartpole_balance mass(log)+length",
        "env_id": "UDUC/CartpoleBalance-v0",
        "randomize": {"pole_mass": (0.05, 10.0, "log"), "pole_length": (0.3, 3.0)},
    },
]


def _stats(ms: list[float]) -> dict[str, float | int]:
    if not ms:
        return {"n": 0}
    a = np.asarray(ms)
    return {"n": int(a.size), "median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90))}


def bench_config(cfg: dict[str, Any], resets: int, warmup: int, seed: int = 0) -> dict[str, Any]:
    """Time alternating resets of the randomized env and the fixed env of one configuration.

    :param cfg: ``{"name", "env_id", "randomize"[, "resolution", "warmup"]}``
    :param resets: timed resets per env
    :param warmup: untimed randomized resets first (fill the cache)
    :param seed: first reset seed
    :return: the row of the results
    """
    from sb3_uduc.envs import make_env
    from sb3_uduc.envs.randomized.patch_cache import PATCH_CACHE

    PATCH_CACHE.clear()
    t0 = time.perf_counter()
    rand = make_env(cfg["env_id"], randomize=cfg["randomize"], resolution=cfg.get("resolution"))
    build_s = time.perf_counter() - t0
    fixed = make_env(cfg["env_id"])
    rand.reset(seed=seed)
    fixed.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(warmup):
        rand.reset()
    warmup_s = time.perf_counter() - t0
    for _ in range(50):
        fixed.reset()
    fixed_ms: list[float] = []
    hit_ms: list[float] = []
    miss_ms: list[float] = []
    for _ in range(resets):
        t0 = time.perf_counter()
        fixed.reset()
        fixed_ms.append((time.perf_counter() - t0) * 1e3)
        misses = PATCH_CACHE.misses
        t0 = time.perf_counter()
        rand.reset()
        dt = (time.perf_counter() - t0) * 1e3
        (miss_ms if PATCH_CACHE.misses != misses else hit_ms).append(dt)
    all_ms = hit_ms + miss_ms
    f_med = float(np.median(fixed_ms))
    row: dict[str, Any] = {
        "name": cfg["name"],
        "env_id": cfg["env_id"],
        "randomize": {k: list(v) for k, v in cfg["randomize"].items()},
        "resolution": rand.resolution,
        "build_s": build_s,
        "warmup_resets": warmup,
        "warmup_s": warmup_s,
        "fixed_reset": _stats(fixed_ms),
        "randomized_reset_all": _stats(all_ms),
        "randomized_reset_hit_or_no_lookup": _stats(hit_ms),
        "randomized_reset_miss": _stats(miss_ms),
        "added_ms_median_all": float(np.median(all_ms)) - f_med,
        "added_ms_median_hit": (float(np.median(hit_ms)) - f_med) if hit_ms else None,
        "added_ms_median_miss": (float(np.median(miss_ms)) - f_med) if miss_ms else None,
        "miss_fraction_timed": len(miss_ms) / max(1, len(all_ms)),
        "cache": PATCH_CACHE.info(),
    }
    rand.close()
    fixed.close()
    return row


def bench_memory(env_id: str, randomize: dict[str, Any], n_entries: int) -> dict[str, Any]:
    """Memory of ``n_entries`` patch-cache entries (numpy bytes and ``tracemalloc`` growth).

    :param env_id: base ID
    :param randomize: a geometry randomization with at least ``n_entries`` grid values
    :param n_entries: entries to fill
    :return: ``{"entries", "nbytes", "bytes_per_entry", "tracemalloc_bytes", "projected_at_maxsize_mb"}``
    """
    from sb3_uduc.envs import make_env
    from sb3_uduc.envs.randomized.patch_cache import PATCH_CACHE

    env = make_env(env_id, randomize=randomize)
    PATCH_CACHE.clear()
    env.reset(seed=0)
    PATCH_CACHE.clear()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    resets = 0
    while len(PATCH_CACHE) < n_entries and resets < 50 * n_entries:
        env.reset()
        resets += 1
    traced = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    info = PATCH_CACHE.info()
    per_entry = traced / max(1, info["size"])
    out = {
        "env_id": env_id,
        "randomize": {k: list(v) for k, v in randomize.items()},
        "entries": info["size"],
        "nbytes": info["nbytes"],
        "bytes_per_entry_numpy": info["nbytes"] / max(1, info["size"]),
        "tracemalloc_bytes": traced,
        "tracemalloc_bytes_per_entry": per_entry,
        "maxsize": info["maxsize"],
        "projected_at_maxsize_mb": per_entry * info["maxsize"] / 2**20,
    }
    env.close()
    PATCH_CACHE.clear()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--resets", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=1500)
    parser.add_argument("--memory-entries", type=int, default=200)
    parser.add_argument("--json", default="benchmarks/results/randomized_reset.json")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    rows = []
    for cfg in CONFIGS:
        row = bench_config(cfg, args.resets, max(args.warmup, cfg.get("warmup", 0)))
        rows.append(row)
        hit = row["added_ms_median_hit"]
        miss = row["added_ms_median_miss"]
        print(
            f"{row['name']:<52} fixed {row['fixed_reset']['median_ms']:.3f} ms | added: all "
            f"{row['added_ms_median_all']:+.3f}, hit {hit if hit is None else f'{hit:+.3f}'}, "
            f"miss {miss if miss is None else f'{miss:+.3f}'} ms (miss fraction {row['miss_fraction_timed']:.2f})",
            flush=True,
        )
    memory = [
        bench_memory("UDUC/WalkerStand-v0", {"thigh": (0.1, 0.7)}, args.memory_entries),
        bench_memory("UDUC/HumanoidWalk-v0", {"head": (0.01, 0.19)}, min(args.memory_entries, 181)),
    ]
    for m in memory:
        print(
            f"memory {m['env_id']}: {m['entries']} entries, {m['bytes_per_entry_numpy']:.0f} B/entry numpy, "
            f"{m['tracemalloc_bytes_per_entry']:.0f} B/entry traced, ~{m['projected_at_maxsize_mb']:.1f} MB at "
            f"maxsize {m['maxsize']}",
            flush=True,
        )
    import mujoco

    result = {
        "benchmark": "randomized_reset",
        "command": "OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python benchmarks/randomized_reset.py",
        "resets": args.resets,
        "warmup": args.warmup,
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "loadavg_at_end": list(os.getloadavg()),
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
            "mujoco": mujoco.__version__,
        },
        "configs": rows,
        "memory": memory,
    }
    os.makedirs(os.path.dirname(args.json) or ".", exist_ok=True)
    with open(args.json, "w") as f:
        json.dump(result, f, indent=2)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
