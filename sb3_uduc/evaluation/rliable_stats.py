"""Aggregates across the (task, parameter) columns with rliable (Agarwal et al. 2021), the ``[stats]`` extra.

A sweep's per-parameter answers are the paired per-seed differences of ``paired.csv`` (our own bootstrap,
:mod:`~sb3_uduc.evaluation.paired`); what rliable adds is the aggregate over columns: the interquartile mean
(IQM), median and mean of the per-seed Robust-AUC with stratified-bootstrap intervals, the probability of
improvement of one learner over another, and performance profiles (the fraction of runs whose Robust-AUC
exceeds each threshold). A run is one training seed; a column one ``(task, parameter)`` pair.

    python -m sb3_uduc.evaluation.rliable_stats docs/results/study-walker_stand --out results/rliable

Point estimates and intervals are deterministic (seeded; numpy's global generator is restored); rliable:
https://github.com/google-research/rliable
"""

from __future__ import annotations

import argparse
import csv
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RLIABLE_FIELDS", "aggregate_rows", "main", "rliable_available", "score_matrices", "write_rliable"]

#: Columns of ``rliable.csv``.
RLIABLE_FIELDS: tuple[str, ...] = (
    "algo",
    "baseline",
    "statistic",
    "value",
    "ci_low",
    "ci_high",
    "runs",
    "columns",
)

_MISSING = "rliable is not installed: pip install -e '.[stats]' (or pip install 'rliable' 'pandas<3')"


def rliable_available() -> bool:
    """:return: whether ``rliable`` imports"""
    try:
        import rliable.library  # noqa: F401
    except ImportError:
        return False
    return True


def score_matrices(
    seed_auc: Iterable[Mapping[str, Any]], algos: Sequence[str] = ()
) -> tuple[dict[str, np.ndarray], list[tuple[str, str]]]:
    """Per-seed Robust-AUC as rliable's ``runs x columns`` matrices.

    Only columns every algorithm has, and only seeds complete on all of them, enter; a row without ``task``
    belongs to the task ``""``.

    :param seed_auc: rows of ``robust_auc_seeds.csv`` (``algo``, ``param``, ``seed``, ``robust_auc``,
        ``complete``; optionally ``task``)
    :param algos: algorithms, in output order (default: as they appear)
    :return: ``({algo: [runs, columns]}, columns)``
    """
    table: dict[str, dict[int, dict[tuple[str, str], float]]] = {}
    for r in seed_auc:
        complete = r.get("complete", True)
        if complete in (False, "false", "False") or not np.isfinite(float(r["robust_auc"])):
            continue
        column = (str(r.get("task", "")), str(r["param"]))
        table.setdefault(str(r["algo"]), {}).setdefault(int(r["seed"]), {})[column] = float(r["robust_auc"])
    names = list(algos) or list(table)
    missing = [a for a in names if a not in table]
    if missing:
        raise ValueError(f"no complete per-seed Robust-AUC for {missing}; algorithms present: {list(table)}")
    per_algo = [set().union(*(set(c) for c in table[a].values())) for a in names]
    columns = sorted(set.intersection(*per_algo)) if per_algo else []
    out = {}
    for a in names:
        runs = [
            [cols[c] for c in columns]
            for _, cols in sorted(table[a].items())
            if all(c in cols for c in columns)
        ]
        out[a] = np.asarray(runs, dtype=np.float64).reshape(len(runs), len(columns))
    return out, columns


def aggregate_rows(
    matrices: Mapping[str, np.ndarray],
    pairs: Sequence[tuple[str, str]] = (),
    reps: int = 10_000,
    seed: int = 0,
    confidence: float = 0.95,
) -> list[dict[str, Any]]:
    """IQM, median and mean with stratified-bootstrap intervals per algorithm, and the probability of
    improvement of each ``(algo, baseline)`` pair.

    :param matrices: :func:`score_matrices`' matrices
    :param pairs: ``(algo, baseline)`` pairs for P(algo > baseline)
    :param reps: bootstrap resamples
    :param seed: seed of the resampling
    :param confidence: interval coverage
    :return: rows with :data:`RLIABLE_FIELDS`
    """
    try:
        from rliable import library as rly
        from rliable import metrics
    except ImportError as exc:
        raise ImportError(_MISSING) from exc

    stats = {
        "iqm": metrics.aggregate_iqm,
        "median": metrics.aggregate_median,
        "mean": metrics.aggregate_mean,
    }
    state = np.random.get_state()  # rliable's stratified bootstrap draws from numpy's global generator
    np.random.seed(int(seed))
    try:
        return _aggregate(rly, stats, metrics, matrices, pairs, reps, seed, confidence)
    finally:
        np.random.set_state(state)


def _aggregate(
    rly: Any,
    stats: Mapping[str, Any],
    metrics: Any,
    matrices: Mapping[str, np.ndarray],
    pairs: Sequence[tuple[str, str]],
    reps: int,
    seed: int,
    confidence: float,
) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    usable = {a: m for a, m in matrices.items() if m.shape[0] >= 1 and m.shape[1] >= 1}
    for name, fn in stats.items():
        point, interval = rly.get_interval_estimates(
            usable,
            lambda x, fn=fn: np.array([fn(x)]),
            reps=int(reps),
            confidence_interval_size=confidence,
            random_state=np.random.RandomState(int(seed)),
        )
        for a in usable:
            rows.append(_row(a, "", name, float(point[a][0]), interval[a][:, 0], usable[a].shape))
    for algo, baseline in pairs:
        if algo not in usable or baseline not in usable:
            continue
        key = f"{algo},{baseline}"
        point, interval = rly.get_interval_estimates(
            {key: (usable[algo], usable[baseline])},
            metrics.probability_of_improvement,
            reps=int(reps),
            confidence_interval_size=confidence,
            random_state=np.random.RandomState(int(seed)),
        )
        rows.append(
            _row(
                algo,
                baseline,
                "probability_of_improvement",
                float(point[key]),
                np.ravel(interval[key]),
                usable[algo].shape,
            )
        )
    return rows


def _row(
    algo: str, baseline: str, statistic: str, value: float, ci: np.ndarray, shape: tuple[int, ...]
) -> dict[str, Any]:
    return {
        "algo": algo,
        "baseline": baseline,
        "statistic": statistic,
        "value": round(value, 4),
        "ci_low": round(float(ci[0]), 4),
        "ci_high": round(float(ci[1]), 4),
        "runs": int(shape[0]),
        "columns": int(shape[1]),
    }


def write_rliable(
    seed_auc: Iterable[Mapping[str, Any]],
    out: str | Path,
    algos: Sequence[str] = (),
    pairs: Sequence[tuple[str, str]] = (),
    labels: Mapping[str, str] | None = None,
    reps: int = 10_000,
    seed: int = 0,
) -> list[Path]:
    """Write ``rliable.csv`` and ``performance_profile.png`` (the fraction of runs x columns whose Robust-AUC
    exceeds each threshold, one line per algorithm).

    :param seed_auc: per-seed Robust-AUC rows (one sweep's, or several tasks' with a ``task`` key)
    :param out: folder
    :param algos: algorithms in order (default: all)
    :param pairs: ``(algo, baseline)`` pairs for the probability of improvement
    :param labels: legend labels
    :param reps: bootstrap resamples
    :param seed: seed of the resampling
    :return: the files written
    """
    matrices, columns = score_matrices(seed_auc, algos)
    if not columns:
        raise ValueError("no (task, parameter) column is complete for every algorithm")
    rows = aggregate_rows(matrices, pairs, reps, seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "rliable.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=RLIABLE_FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return [csv_path, _plot_profiles(matrices, out / "performance_profile.png", labels or {})]


def _plot_profiles(matrices: Mapping[str, np.ndarray], path: Path, labels: Mapping[str, str]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    taus = np.linspace(0.0, 1.0, 101)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for algo, m in matrices.items():
        if m.size:
            ax.plot(taus, [(m > t).mean() for t in taus], label=f"{labels.get(algo, algo)} (n={m.shape[0]})")
    ax.set_xlabel("Robust-AUC threshold")
    ax.set_ylabel("fraction of runs x columns above")
    ax.set_title("performance profile (per-seed Robust-AUC)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _folder_rows(folder: Path) -> tuple[list[dict[str, Any]], str]:
    path = folder / "robust_auc_seeds.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{folder}: no robust_auc_seeds.csv (not a sweep's results folder)")
    task = folder.name
    meta = folder / "sweep.json"
    if meta.is_file():
        task = str(json.loads(meta.read_text(encoding="utf-8")).get("task", task))
    with path.open(encoding="utf-8") as f:
        rows = [{**r, "task": task} for r in csv.DictReader(f)]
    return rows, task


def main(argv: Sequence[str] | None = None) -> int:
    """Aggregate one or more sweep folders (their ``robust_auc_seeds.csv``).

    :param argv: arguments without the program name
    :return: exit code
    """
    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc.evaluation.rliable_stats", description=__doc__.splitlines()[0]
    )
    p.add_argument("folders", nargs="+", type=Path, help="sweep results folders")
    p.add_argument("--algos", nargs="+", default=(), help="algorithms (default: those every folder has)")
    p.add_argument("--baseline", default="nll", help="P(algo > baseline) for every other algorithm")
    p.add_argument("--reps", type=int, default=10_000, help="bootstrap resamples")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    args = p.parse_args(argv)
    if not rliable_available():
        print(f"error: {_MISSING}")
        return 2
    rows: list[dict[str, Any]] = []
    try:
        for folder in args.folders:
            rows += _folder_rows(folder)[0]
        algos = list(args.algos) or sorted(
            set.intersection(
                *({r["algo"] for r in rows if r["task"] == t} for t in {r["task"] for r in rows})
            )
        )
        pairs = [(a, args.baseline) for a in algos if a != args.baseline]
        files = write_rliable(rows, args.out, algos, pairs, reps=args.reps)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}")
        return 2
    print("Files: " + ", ".join(str(f) for f in files))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
