"""Sample efficiency: evaluation return vs env steps of SAC and SACWithModel, several seeds, resumable.

Learners (all from one zoo entry, default ``UDUC/WalkerStand-v0@cpu``):

- ``sac``: SAC at 1 gradient step per env step (what a user would pick instead of a model-based learner);
- ``sac-utd``: SAC at the entry's ``gradient_steps`` (the model-based learners' update rate), so the gain of
  the model can be told apart from the gain of the extra updates;
- ``nll``: SACWithModel with the plain NLL loss (MBPO);
- ``uduc``: SACWithModel with the UDUC loss (MBPO+UDUC).

The SAC learners are :class:`sb3_uduc.FastSAC` (SB3's SAC with the same fast update SACWithModel uses, and
the entry's ``ent_coef_lr``), so the comparison differs only in the model. Every ``--eval-freq`` env steps
each learner plays ``--eval-episodes`` deterministic episodes on a separate env reset with seeds
``10_000 + i`` (the same initial states for every learner and evaluation: common random numbers).

Each finished (learner, seed) run is appended as one JSON line to ``<out>/runs.jsonl`` (curve, wall time,
time split, per-model-update statistics, the resolved settings, code version and CPU), its final model kept as
``<out>/models/<learner>-seed<seed>.zip`` (``--no-save-models``: not kept; the robustness sweep and the tuner
import these runs instead of retraining: ``--import-runs``), and skipped when the command is run again, so the benchmark can be
run in pieces, in parallel (one process per core, e.g. ``--learners sac nll`` and ``--learners sac-utd uduc``),
and across sessions; processes on the same folder take runs from one list (claim files in ``<out>/claims``). ``--report`` (or the end of every run) rewrites ``<out>/curves.csv``,
``<out>/summary.json`` and ``<out>/sample_efficiency.png`` (median and IQR over seeds) from the JSONL.

    python benchmarks/sample_efficiency.py                                     # the recorded study
    python benchmarks/sample_efficiency.py --learners nll --seeds 0 --steps 3000 --eval-freq 1000 \\
        --out /tmp/se_quick                                                    # a quick look
    python benchmarks/sample_efficiency.py --report                            # tables and figure only
"""

from __future__ import annotations

import argparse
import copy
import csv
import hashlib
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
# a script run from a worktree (a frozen copy of the code for a long study) imports that copy's package, not the
# one the editable install points to
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch as th
from rich.console import Console
from rich.table import Table
from stable_baselines3.common.callbacks import BaseCallback

from sb3_uduc import tune_malloc
from sb3_uduc.envs import make_env
from sb3_uduc.evaluation.episodes import deterministic_predictor
from sb3_uduc.evaluation.host import code_version, cpu_model
from sb3_uduc.fast_sac.fast_sac import FastSAC
from sb3_uduc.sac_with_model import SACWithModel
from sb3_uduc.train.settings import resolve_hyperparams

LEARNERS: tuple[str, ...] = ("sac", "sac-utd", "nll", "uduc")
LABELS: dict[str, str] = {
    "sac": "SAC (1 update/step)",
    "sac-utd": "SAC (matched updates/step)",
    "nll": "MBPO (nll)",
    "uduc": "MBPO+UDUC",
}
EVAL_SEED_BASE = 10_000

#: Published results at 20k env steps (means over seeds of the authors' per-seed files; BRO at 25k), drawn as
#: marks on the figure: SAC, DreamerV3 and DHMBPO from 4kubo/erl_lib results/main/dmc, BRO (UTD 10) from the
#: SimbaV2 repository's results/baseline/bro_utd10.csv, MR.Q from facebookresearch/MRQ.
ANCHORS_20K: dict[str, dict[str, tuple[float, int]]] = {
    "UDUC/WalkerStand-v0": {
        "SAC": (381, 20_000), "DreamerV3": (433, 20_000), "MR.Q": (144, 20_000), "BRO": (886, 25_000),
        "DHMBPO": (889, 20_000),
    },
    "UDUC/WalkerWalk-v0": {
        "SAC": (152, 20_000), "DreamerV3": (174, 20_000), "MR.Q": (30, 20_000), "BRO": (747, 25_000),
        "DHMBPO": (590, 20_000),
    },
}  # fmt: skip


class SeededEvalCallback(BaseCallback):
    """Every ``eval_freq`` env steps: ``n_episodes`` deterministic episodes, episode ``i`` reset with seed
    ``seed_base + i``.

    :param env_id: evaluation env ID
    :param eval_freq: env steps between evaluations
    :param n_episodes: episodes per evaluation
    :param seed_base: seed of the first episode
    """

    def __init__(self, env_id: str, eval_freq: int, n_episodes: int, seed_base: int = EVAL_SEED_BASE) -> None:
        super().__init__(verbose=0)
        self.env = make_env(env_id)
        self.eval_freq = int(eval_freq)
        self.n_episodes = int(n_episodes)
        self.seed_base = int(seed_base)
        self.timesteps: list[int] = []
        self.returns: list[list[float]] = []
        self.eval_s = 0.0

    def evaluate(self) -> list[float]:
        """Play the evaluation episodes with the current policy.

        :return: one return per episode
        """
        out = []
        predictor = deterministic_predictor(self.model)  # SB3's actions, without predict's per-call overhead
        for i in range(self.n_episodes):
            obs, _ = self.env.reset(seed=self.seed_base + i)
            total, done = 0.0, False
            while not done:
                action, _ = predictor.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = self.env.step(action)
                total += float(reward)
                done = terminated or truncated
            out.append(total)
        return out

    def _on_step(self) -> bool:
        if self.num_timesteps % self.eval_freq == 0:
            t0 = time.perf_counter()
            self.timesteps.append(int(self.num_timesteps))
            self.returns.append(self.evaluate())
            self.eval_s += time.perf_counter() - t0
        return True


class ModelStatsCallback(BaseCallback):
    """Collects ``SACWithModel.last_model_stats`` after every model update."""

    def __init__(self) -> None:
        super().__init__(verbose=0)
        self.updates: list[dict[str, float]] = []
        self._seen = 0

    def _on_step(self) -> bool:
        n = int(getattr(self.model, "_n_model_updates", 0))
        if n > self._seen:
            self._seen = n
            stats = dict(getattr(self.model, "last_model_stats", {}))
            keep = (
                "num_timesteps",
                "holdout_r2",
                "train_steps",
                "epochs",
                "fit_time_s",
                "n_train",
                "rollout_out_of_range",
                "nonfinite",
            )
            self.updates.append(
                {k: round(float(v), 5) for k, v in stats.items() if k in keep or k.startswith("holdout_r2_")}
            )
        return True


def build(
    name: str, args: argparse.Namespace, seed: int, overrides: dict[str, Any] | None = None
) -> tuple[Any, dict[str, Any]]:
    """The learner ``name`` built from the zoo entry.

    :param name: one of :data:`LEARNERS`
    :param args: parsed arguments
    :param seed: training seed
    :param overrides: hyperparameters that replace the entry's (``benchmarks/mbpo_settings.py``)
    :return: an SB3 algorithm and its constructor keyword arguments (``policy`` included)
    """
    if name in ("sac", "sac-utd"):
        kwargs, _ = resolve_hyperparams(args.env, None, args.variant, "sac_with_model", {})
        keep = set(FastSAC.valid_kwargs())
        kwargs = {k: v for k, v in kwargs.items() if k in keep or k == "policy"}
        kwargs.update(overrides or {})
        if name == "sac":
            kwargs["gradient_steps"] = 1
        settings = copy.deepcopy(kwargs)  # SB3 edits policy_kwargs in place
        policy = kwargs.pop("policy")
        return FastSAC(policy, make_env(args.env), seed=seed, device="cpu", **kwargs), settings
    kwargs, _ = resolve_hyperparams(args.env, None, args.variant, "sac_with_model", {"model_loss": name})
    kwargs.update(overrides or {})
    settings = copy.deepcopy(kwargs)  # SB3 edits policy_kwargs in place
    policy = kwargs.pop("policy")
    return SACWithModel(
        policy, make_env(args.env), seed=seed, device="cpu", zoo_variant=None, **kwargs
    ), settings


def run_one(
    name: str, seed: int, args: argparse.Namespace, console: Console, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Train one learner with periodic seeded evaluation.

    :param name: one of :data:`LEARNERS`
    :param seed: training seed
    :param args: parsed arguments
    :param console: rich console for progress lines
    :param overrides: hyperparameters that replace the entry's
    :return: the run's record (one JSON line)
    """
    model, settings = build(name, args, seed, overrides)
    eval_cb = SeededEvalCallback(args.env, args.eval_freq, args.eval_episodes)
    stats_cb = ModelStatsCallback()
    t0 = time.perf_counter()
    model.learn(args.steps, callback=[eval_cb, stats_cb], progress_bar=args.progress)
    wall = time.perf_counter() - t0
    saved: dict[str, Any] = {}
    if getattr(
        args, "save_models", False
    ):  # the final policy, for the robustness study and the coefficient tuner
        path = Path(args.out) / "models" / f"{name}-seed{seed}.zip"
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(path)
        saved = {
            "model": str(path.relative_to(args.out)),
            "model_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "class_path": f"{type(model).__module__}:{type(model).__qualname__}",
        }
    record = {
        "learner": name,
        "seed": seed,
        "env": args.env,
        "variant": args.variant,
        "steps": args.steps,
        "gradient_steps": int(model.gradient_steps),
        "timesteps": eval_cb.timesteps,
        "returns": eval_cb.returns,
        "wall_s": round(wall, 1),
        "eval_s": round(eval_cb.eval_s, 1),
        "timings": {k: round(v, 1) for k, v in dict(getattr(model, "timings", {})).items()},
        "model_updates": stats_cb.updates,
        "kwargs": json.loads(json.dumps(settings, default=repr)),
        **saved,
        "load_avg": [round(x, 2) for x in os.getloadavg()],
        "host": platform.node(),
        "code": code_version(),
        "cpu": cpu_model(),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    final = np.median(eval_cb.returns[-1]) if eval_cb.returns else float("nan")
    console.print(f"{name} seed {seed}: {wall / 60:.1f} min, final median return {final:.1f}")
    return record


def load_runs(path: Path) -> list[dict[str, Any]]:
    """The finished runs of ``runs.jsonl`` (later duplicates of a (learner, seed) win).

    :param path: JSONL path
    :return: runs
    """
    if not path.exists():
        return []
    by_key: dict[tuple[str, int], dict[str, Any]] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            run = json.loads(line)
            by_key[(run["learner"], int(run["seed"]))] = run
    return list(by_key.values())


def claim(out: Path, name: str, seed: int) -> bool:
    """Claim the (learner, seed) run for this process (a claim file created exclusively).

    A claim left by a process that no longer runs (killed, or from an earlier session) is taken over.

    :param out: results folder
    :param name: learner
    :param seed: seed
    :return: whether this process may run it
    """
    folder = out / "claims"
    folder.mkdir(exist_ok=True)
    path = folder / f"{name}-{seed}"
    me = f"{platform.node()} {os.getpid()}"
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            host, _, pid = path.read_text().partition(" ")
            alive = (
                host == platform.node() and pid.strip().isdigit() and Path(f"/proc/{pid.strip()}").exists()
            )
            if alive and pid.strip() != str(os.getpid()):
                return False
            path.unlink(missing_ok=True)  # stale: its process is gone
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(me)
        return True
    return False


def report(out: Path, console: Console) -> None:
    """Rewrite ``curves.csv``, ``summary.json`` and ``sample_efficiency.png`` from ``runs.jsonl``.

    :param out: results folder
    :param console: rich console for the table
    """
    runs = load_runs(out / "runs.jsonl")
    if not runs:
        console.print("no finished runs yet")
        return
    learners = [n for n in LEARNERS if any(r["learner"] == n for r in runs)]
    with (out / "curves.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["env", "learner", "seed", "timesteps", "median_return", "mean_return"])
        for run in sorted(runs, key=lambda r: (LEARNERS.index(r["learner"]), r["seed"])):
            for t, rets in zip(run["timesteps"], run["returns"], strict=True):
                writer.writerow(
                    [
                        run["env"],
                        run["learner"],
                        run["seed"],
                        t,
                        f"{np.median(rets):.2f}",
                        f"{np.mean(rets):.2f}",
                    ]
                )
    summary: dict[str, Any] = {}
    for name in learners:
        group = [r for r in runs if r["learner"] == name]
        n_points = min(len(r["timesteps"]) for r in group)
        steps = group[0]["timesteps"][:n_points]
        per_seed = np.array([[np.mean(rets) for rets in r["returns"][:n_points]] for r in group])
        summary[name] = {
            "seeds": sorted(int(r["seed"]) for r in group),
            "timesteps": steps,
            "median": np.median(per_seed, axis=0).round(1).tolist(),
            "q25": np.percentile(per_seed, 25, axis=0).round(1).tolist(),
            "q75": np.percentile(per_seed, 75, axis=0).round(1).tolist(),
            "wall_min": [round(r["wall_s"] / 60, 1) for r in group],
            "timings_s": [r["timings"] for r in group],
            "final": final_scores(group),
        }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "table.md").write_text(markdown_table(summary, runs))
    plot(
        summary,
        out / "sample_efficiency.png",
        f"{runs[0]['env']} ({runs[0]['variant']} config)",
        ANCHORS_20K.get(runs[0]["env"], {}),
    )
    table = Table(title="evaluation return: median over seeds of the mean over episodes")
    table.add_column("env steps", justify="right")
    for name in learners:
        table.add_column(f"{name} (n={len(summary[name]['seeds'])})", justify="right")
    all_steps = sorted({t for name in learners for t in summary[name]["timesteps"]})
    for t in all_steps:
        cells = []
        for name in learners:
            s = summary[name]
            cells.append(f"{s['median'][s['timesteps'].index(t)]:.0f}" if t in s["timesteps"] else "")
        table.add_row(str(t), *cells)
    table.add_row("wall min", *(", ".join(f"{w:.0f}" for w in summary[n]["wall_min"]) for n in learners))
    console.print(table)


#: The pre-registered 20k reading (BENCHMARKS.md, "The 20k rule"): a run's score is the mean over its last
#: evaluations (16k, 18k, 20k at the default schedule) of the mean return over episodes; a learner's figures are
#: the median and the worst score over its seeds.
FINAL_EVALS = 3


def final_scores(group: list[dict[str, Any]]) -> dict[str, Any]:
    """The 20k reading of one learner's runs.

    :param group: the learner's finished runs
    :return: ``{"timesteps": the evaluations averaged, "per_seed": {seed: score}, "median", "worst"}``
    """
    per_seed = {
        int(r["seed"]): round(float(np.mean([np.mean(x) for x in r["returns"][-FINAL_EVALS:]])), 1)
        for r in group
    }
    scores = list(per_seed.values())
    return {
        "timesteps": group[0]["timesteps"][-FINAL_EVALS:],
        "per_seed": dict(sorted(per_seed.items())),
        "median": round(float(np.median(scores)), 1),
        "worst": round(float(np.min(scores)), 1),
    }


def markdown_table(summary: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    """The BENCHMARKS.md table: median [25 %, 75 %] over seeds per evaluation, then wall time and its split.

    :param summary: as written to ``summary.json``
    :param runs: the finished runs
    :return: Markdown text
    """
    learners = list(summary)
    head = "| env steps | " + " | ".join(
        f"{LABELS.get(n, n)} (n={len(summary[n]['seeds'])})" for n in learners
    )
    lines = [head + " |", "|" + " --- |" * (len(learners) + 1)]
    steps = sorted({t for n in learners for t in summary[n]["timesteps"]})
    for t in steps:
        cells = []
        for n in learners:
            s = summary[n]
            if t in s["timesteps"]:
                i = s["timesteps"].index(t)
                cells.append(f"{s['median'][i]:.0f} [{s['q25'][i]:.0f}, {s['q75'][i]:.0f}]")
            else:
                cells.append("")
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    walls = []
    splits = []
    for n in learners:
        group = [r for r in runs if r["learner"] == n]
        walls.append(", ".join(f"{r['wall_s'] / 60:.0f}" for r in sorted(group, key=lambda r: r["seed"])))
        t = [r["timings"] for r in group if r["timings"]]
        if t:
            m = {k: float(np.median([x[k] for x in t])) / 60 for k in t[0]}
            splits.append(
                f"SAC {m.get('sac_train_s', 0):.0f} / model {m.get('model_train_s', 0):.1f} / "
                f"rollouts {m.get('rollout_s', 0):.1f}"
            )
        else:
            splits.append("")
    lines.append("| wall min per seed | " + " | ".join(walls) + " |")
    lines.append("| median split, min | " + " | ".join(splits) + " |")
    seeds = sorted({s for n in learners for s in summary[n]["final"]["per_seed"]})
    window = "/".join(f"{t // 1000}k" for t in summary[learners[0]]["final"]["timesteps"])
    lines += [
        "",
        f"Per-seed score (mean of the evaluations at {window}, each the mean over episodes), median and worst seed:",
        "",
        "| learner | " + " | ".join(f"seed {s}" for s in seeds) + " | median | worst |",
        "|" + " --- |" * (len(seeds) + 3),
    ]
    for n in learners:
        f = summary[n]["final"]
        cells = [f"{f['per_seed'][s]:.0f}" if s in f["per_seed"] else "" for s in seeds]
        lines.append(
            f"| {LABELS.get(n, n)} | " + " | ".join(cells) + f" | {f['median']:.0f} | {f['worst']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def plot(
    summary: dict[str, Any], path: Path, title: str, anchors: dict[str, tuple[float, int]] | None = None
) -> None:
    """Median and IQR over seeds of the evaluation return vs env steps, with published results as marks.

    :param summary: as written to ``summary.json``
    :param path: PNG path
    :param title: figure title
    :param anchors: label -> (return, env steps) of published results (:data:`ANCHORS_20K`)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for name, s in summary.items():
        t = np.array(s["timesteps"])
        ax.plot(t, s["median"], marker="o", ms=3, label=f"{LABELS.get(name, name)} (n={len(s['seeds'])})")
        ax.fill_between(t, s["q25"], s["q75"], alpha=0.2)
    for label, (value, steps) in (anchors or {}).items():
        ax.plot([steps], [value], marker="_", ms=14, mew=2, color="0.3")
        ax.annotate(
            label, (steps, value), xytext=(6, -3), textcoords="offset points", fontsize=7, color="0.3"
        )
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return (median, IQR over seeds)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="UDUC/WalkerStand-v0")
    p.add_argument("--variant", default="cpu")
    p.add_argument(
        "--learners",
        nargs="+",
        default=["nll", "uduc", "sac-utd", "sac"],
        choices=list(LEARNERS),
        help="in this order within each seed; several processes on the same --out share the work",
    )
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=20_000, help="env steps per run")
    p.add_argument("--eval-freq", type=int, default=2000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--progress", action="store_true", help="SB3's progress bar")
    p.add_argument(
        "--no-save-models", dest="save_models", action="store_false", help="do not keep <out>/models/*.zip"
    )
    p.add_argument("--report", action="store_true", help="only rewrite the tables and figure")
    p.add_argument("--out", default="benchmarks/results/sample_efficiency")
    args = p.parse_args()
    th.set_num_threads(args.threads)
    tune_malloc()
    console = Console(width=120)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report:
        # Seed-major order: every learner's seed 0 first, so a partial study is already a comparison.
        for seed in args.seeds:
            for name in args.learners:
                done = {(r["learner"], int(r["seed"])) for r in load_runs(out / "runs.jsonl")}
                if (name, seed) in done or not claim(out, name, seed):
                    continue
                console.print(
                    f"[bold]{name}[/bold] seed {seed} on {args.env} ({args.variant}), {args.steps} steps"
                )
                record = run_one(name, seed, args, console)
                with (out / "runs.jsonl").open("a") as fh:
                    fh.write(json.dumps(record) + "\n")
                report(out, console)
    report(out, console)


if __name__ == "__main__":
    main()
