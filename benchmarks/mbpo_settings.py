"""MBPO settings of the CPU entry, measured: real_ratio and the model-rollout length, one change at a time.

Each setting is the CPU entry (``UDUC/WalkerStand-v0@cpu``, ``model_loss=nll``) with ONE option changed
(:data:`SETTINGS`). Every setting is trained for ``--steps`` env steps (default 10k) on ``--seeds`` and
evaluated like ``benchmarks/sample_efficiency.py`` (every ``--eval-freq`` steps, 10 deterministic episodes
reset with seeds ``10_000 + i``). The baseline (the entry as it is) is not rerun: it is the ``nll`` runs of
the sample-efficiency study, cut at ``--steps`` (same seeds and code, so the same runs up to that step: no
schedule of the entry depends on the total number of steps).

Finished runs go to ``<out>/runs.jsonl`` (resumable; several processes share the work through claim files);
``--report`` writes ``<out>/table.md``, ``<out>/summary.json`` and ``<out>/mbpo_settings.png``.

    OMP_NUM_THREADS=1 python benchmarks/mbpo_settings.py &        # twice: one process per core
    python benchmarks/mbpo_settings.py --report
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch as th
from rich.console import Console
from sample_efficiency import claim, load_runs, plot, run_one  # benchmarks/ is the script's folder

from sb3_uduc import tune_malloc

#: setting name -> (what changes, the SACWithModel keyword overrides). ``base`` is the entry itself.
SETTINGS: dict[str, tuple[str, dict[str, Any]]] = {
    "base": ("the CPU entry: real_ratio 0.05, rollout length 1", {}),
    "rr0.2": ("real_ratio 0.2", {"real_ratio": 0.2}),
    "rr0.5": ("real_ratio 0.5", {"real_ratio": 0.5}),
    "h1to5": ("rollout length 1 -> 5 over epochs 1-10", {"rollout_schedule": [1, 10, 1, 5]}),
    # the learner's candidates (issue "A learner that stands in every seed"), against base-now: the entry run
    # with the current code (the sample-efficiency runs are from older code and do not reproduce; seeds 1 and 2
    # come from benchmarks/seed_diagnosis.py's runs, same code and evaluation, cut at --steps)
    "base-now": ("the CPU entry, current code", {}),
    "ln-critic": (
        "LayerNorm in the critics",
        {"policy_kwargs": {"net_arch": [256, 256], "critic_layer_norm": True}},
    ),
    "ln-both": (
        "LayerNorm in the critics and the actor",
        {"policy_kwargs": {"net_arch": [256, 256], "critic_layer_norm": True, "actor_layer_norm": True}},
    ),
    "actor4": (
        "actor (and temperature) updated every 4th gradient step (Table 4)",
        {"actor_update_interval": 4},
    ),
    "actor4-gs20": (
        "actor every 4th step, 20 critic updates per env step (Table 4's 20)",
        {"actor_update_interval": 4, "gradient_steps": 20},
    ),
    "reset5k": ("SAC networks reset every 5k env steps (SR-SAC)", {"reset_interval": 5000}),
    # the diagnosis's point 5: the entry's temperature lr 3e-3 (Table 4) takes alpha from 1 to ~0.012 within
    # 2k-4k env steps, before the walker has found how to get up from every start; SB3's default is the lr, 3e-4
    "entlr3e-4": (
        "temperature learning rate 3e-4 (SB3's default) instead of Table 4's 3e-3",
        {"ent_coef_lr": 3e-4},
    ),
}


def report(out: Path, baseline: Path, steps: int, console: Console) -> None:
    """Write ``table.md``, ``summary.json`` and the figure from the runs and the cut baseline.

    :param out: this benchmark's results folder
    :param baseline: the sample-efficiency ``runs.jsonl`` (its ``nll`` runs are the baseline)
    :param steps: cut every curve at this env step
    :param console: rich console
    """
    runs = [r for r in load_runs(out / "runs.jsonl") if r["learner"] in SETTINGS]
    base = [dict(r, learner="base") for r in load_runs(baseline) if r["learner"] == "nll"]
    diagnosis = baseline.parent.parent / "seed_diagnosis" / "runs.jsonl"  # the same entry, current code
    done_now = {int(r["seed"]) for r in runs if r["learner"] == "base-now"}
    runs += [
        dict(r, learner="base-now")
        for r in load_runs(diagnosis)
        if r["learner"] == "nll" and not r.get("overrides") and int(r["seed"]) not in done_now
    ]
    seeds = sorted({int(r["seed"]) for r in runs})
    runs += [r for r in base if int(r["seed"]) in seeds]
    summary: dict[str, Any] = {}
    for name, (what, overrides) in SETTINGS.items():
        group = sorted((r for r in runs if r["learner"] == name), key=lambda r: r["seed"])
        if not group:
            continue
        keep = [i for i, t in enumerate(group[0]["timesteps"]) if t <= steps]
        if not keep:
            continue
        per_seed = np.array([[np.mean(r["returns"][i]) for i in keep] for r in group])
        r2 = [
            next((u["holdout_r2"] for u in reversed(r["model_updates"]) if u["num_timesteps"] <= steps), None)
            for r in group
        ]
        summary[name] = {
            "change": what,
            "overrides": overrides,
            "seeds": [int(r["seed"]) for r in group],
            "timesteps": [group[0]["timesteps"][i] for i in keep],
            "per_seed": per_seed.round(1).tolist(),
            "median": np.median(per_seed, axis=0).round(1).tolist(),
            "q25": np.percentile(per_seed, 25, axis=0).round(1).tolist(),
            "q75": np.percentile(per_seed, 75, axis=0).round(1).tolist(),
            "holdout_r2_at_end": r2,
            # rows the rollout bounds cut, summed over the model updates (None: a run from before the guard)
            "rows_cut": None
            if any("rollout_out_of_range" not in u for r in group for u in r["model_updates"])
            else sum(u["rollout_out_of_range"] for r in group for u in r["model_updates"]),
            # the baseline's wall time is that of a longer run: only this benchmark's own runs have one
            "wall_min": [
                round(r["wall_s"] / 60, 1) if int(r.get("steps", steps)) <= steps else None for r in group
            ],
        }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    lines = [
        f"| setting (one change to the CPU entry, nll) | seeds | return at each evaluation up to {steps}, "
        "median over seeds | per seed at the end | per seed, mean of all evaluations | model R² at the end "
        "| rows cut by the bounds | wall min |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, s in summary.items():
        curve = " / ".join(f"{v:.0f}" for v in s["median"])
        ends = ", ".join(f"{row[-1]:.0f}" for row in s["per_seed"])
        r2 = ", ".join("" if v is None else f"{v:.2f}" for v in s["holdout_r2_at_end"])
        wall = ", ".join("(cut)" if w is None else f"{w:.0f}" for w in s["wall_min"])  # cut: a longer run's
        means = ", ".join(f"{np.mean(row):.0f}" for row in s["per_seed"])
        cut = s["rows_cut"]
        cut_text = "not logged" if cut is None else f"{cut:.0f}"
        lines.append(
            f"| {name}: {s['change']} | {len(s['seeds'])} | {curve} | {ends} | {means} | {r2} | {cut_text} "
            f"| {wall} |"
        )
    steps_row = " / ".join(str(t) for t in next(iter(summary.values()))["timesteps"]) if summary else ""
    lines.append(f"\nEvaluations at env steps {steps_row}.")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    if summary:
        plot(summary, out / "mbpo_settings.png", f"MBPO settings, {steps} env steps (walker_stand, cpu, nll)")
    console.print("\n".join(lines))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--settings",
        nargs="+",
        default=[n for n in SETTINGS if n != "base"],
        choices=[n for n in SETTINGS if n != "base"],
    )
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    p.add_argument("--steps", type=int, default=10_000)
    p.add_argument("--eval-freq", type=int, default=2000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--progress", action="store_true", help="SB3's progress bar")
    p.add_argument("--report", action="store_true", help="only rewrite the table and figure")
    p.add_argument("--out", default="benchmarks/results/mbpo_settings")
    p.add_argument("--baseline", default="benchmarks/results/sample_efficiency/runs.jsonl")
    args = p.parse_args()
    # what run_one/build of the sample-efficiency benchmark read from the namespace
    args.env, args.variant = "UDUC/WalkerStand-v0", "cpu"
    th.set_num_threads(args.threads)
    tune_malloc()
    console = Console(width=140)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report:
        for seed in args.seeds:
            for name in args.settings:
                done = {(r["learner"], int(r["seed"])) for r in load_runs(out / "runs.jsonl")}
                if (name, seed) in done or not claim(out, name, seed):
                    continue
                console.print(f"[bold]{name}[/bold] ({SETTINGS[name][0]}) seed {seed}, {args.steps} steps")
                record = run_one("nll", seed, args, console, overrides=SETTINGS[name][1])
                record.update(learner=name, overrides=SETTINGS[name][1])
                with (out / "runs.jsonl").open("a") as fh:
                    fh.write(json.dumps(record) + "\n")
                report(out, Path(args.baseline), args.steps, console)
    report(out, Path(args.baseline), args.steps, console)


if __name__ == "__main__":
    main()
