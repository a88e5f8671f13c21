"""Does a training process beside it slow a run down? Short CPU-entry runs on an idle machine vs beside one other.

The benchmark's 20k-step runs ran one process per core on a 2-core host; "a 20k-step run on one idle core"
(the sample-efficiency goal) is measured by them only if a neighbour on the other core costs nothing. This
script answers that: it times a short walker_stand run of the ``@cpu`` entry (``SACWithModel``, seed 0:
1,000 random steps, then ``--steps - 1000`` steps of 10 SAC updates each, and the model fits) in rounds that
alternate between

- ``idle``: every process given with ``--pause`` stopped (``SIGSTOP``): nothing else runs;
- ``neighbour``: the first of them running again (one other process on the other core).

All of them are resumed (``SIGCONT``) at the end, also after an error. Each round writes a JSON line to
``--out`` (wall time, the learner's own split ``sac_train_s`` / ``model_train_s`` / ``rollout_s``, ms per SAC
update, load average); the summary is the median over round pairs of neighbour / idle.

    python benchmarks/neighbour_cost.py --pause 1234 5678        # the PIDs of the training processes
    python benchmarks/neighbour_cost.py --pause 1234 --rounds 4 --steps 1500
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's sb3_uduc first

import torch as th

from sb3_uduc import tune_malloc
from sb3_uduc.evaluation.host import code_version, cpu_model
from sb3_uduc.sac_with_model import SACWithModel


def probe(steps: int, label: str) -> dict[str, Any]:
    """One short run of the walker_stand CPU entry.

    :param steps: env steps (> the entry's 1,000 random steps)
    :param label: the round's kind
    :return: its timings
    """
    model = SACWithModel("UDUC/WalkerStand-v0", zoo_variant="cpu", seed=0)
    start = time.perf_counter()
    model.learn(steps)
    wall = time.perf_counter() - start
    updates = (steps - model.learning_starts) * model.gradient_steps
    return {
        "label": label,
        "steps": steps,
        "wall_s": round(wall, 2),
        **{k: round(v, 2) for k, v in model.timings.items()},
        "sac_ms_per_update": round(1000 * model.timings["sac_train_s"] / updates, 3),
        "load": round(os.getloadavg()[0], 2),
        "code": code_version(),
        "cpu": cpu_model(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pause", type=int, nargs="+", required=True, help="PIDs stopped in idle rounds")
    parser.add_argument("--rounds", type=int, default=2, help="idle/neighbour pairs (default: 2)")
    parser.add_argument("--steps", type=int, default=1500, help="env steps per round (default: 1500)")
    parser.add_argument("--out", default="benchmarks/results/neighbour_cost.jsonl")
    args = parser.parse_args()
    if args.steps <= 1000:
        parser.error(f"--steps must exceed the entry's 1000 random steps, got {args.steps}")
    th.set_num_threads(1)
    tune_malloc()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        for _ in range(args.rounds):
            for label in ("idle", "neighbour"):
                for pid in args.pause:
                    os.kill(pid, signal.SIGSTOP)
                if label == "neighbour":
                    os.kill(args.pause[0], signal.SIGCONT)
                time.sleep(3)
                rows.append(probe(args.steps, label))
                with out.open("a", encoding="utf-8") as f:
                    f.write(json.dumps(rows[-1]) + "\n")
    finally:  # resume every process, also one whose neighbour has ended meanwhile
        for pid in args.pause:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)
    ratios = [
        b["sac_ms_per_update"] / a["sac_ms_per_update"] for a, b in zip(rows[::2], rows[1::2], strict=True)
    ]
    walls = [b["wall_s"] / a["wall_s"] for a, b in zip(rows[::2], rows[1::2], strict=True)]
    print(
        f"neighbour / idle: SAC update {statistics.median(ratios):.2f}x, wall {statistics.median(walls):.2f}x "
        f"(medians over {len(ratios)} pairs); rows in {out}"
    )


if __name__ == "__main__":
    main()
