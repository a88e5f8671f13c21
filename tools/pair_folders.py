"""Paired per-seed Robust-AUC differences of one learner in one sweep folder against one in another.

For a variant that runs in its own folder (``eval --hyperparams uduc_tau=0.5 --out B``) beside the study's
learner (folder A): the same task, grid, episodes and seeds, so the per-seed Robust-AUCs
(``robust_auc_seeds.csv``) pair by seed. Prints a Markdown table, per parameter, of both learners' per-seed
Robust-AUC, the mean difference (B − A) and its 95 % bootstrap interval
(:func:`sb3_uduc.evaluation.paired.bootstrap_mean_ci`), then both learners' nominal medians (``nominal.csv``).

Usage: ``python tools/pair_folders.py FOLDER_A ALGO_A FOLDER_B ALGO_B [LABEL_A LABEL_B]``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from sb3_uduc.evaluation.paired import bootstrap_mean_ci


def _seed_auc(folder: Path, algo: str) -> dict[str, dict[int, float]]:
    out: dict[str, dict[int, float]] = {}
    with (folder / "robust_auc_seeds.csv").open(encoding="utf-8") as f:
        for row in csv.DictReader(f):
            if row["algo"] == algo and row["complete"] == "true":
                out.setdefault(row["param"], {})[int(row["seed"])] = float(row["robust_auc"])
    return out


def _nominal(folder: Path, algo: str) -> dict[int, float]:
    with (folder / "nominal.csv").open(encoding="utf-8") as f:
        return {int(r["seed"]): float(r["median"]) for r in csv.DictReader(f) if r["algo"] == algo}


def pair_table(
    folder_a: Path,
    algo_a: str,
    folder_b: Path,
    algo_b: str,
    label_a: str | None = None,
    label_b: str | None = None,
) -> str:
    """The Markdown table (see the module docstring).

    :param folder_a: sweep folder of the reference learner
    :param algo_a: its algorithm name there
    :param folder_b: sweep folder of the compared learner
    :param algo_b: its algorithm name there
    :param label_a: column label of A (default ``algo_a``)
    :param label_b: column label of B (default ``algo_b``)
    :return: the table, ending with a newline
    :raises SystemExit: when the two folders share no seed of a parameter
    """
    la, lb = label_a or algo_a, label_b or algo_b
    auc_a, auc_b = _seed_auc(folder_a, algo_a), _seed_auc(folder_b, algo_b)
    lines = [
        f"| parameter | seeds | {la} | {lb} | mean {lb} − {la} | 95 % interval |",
        "|---|---|---|---|---:|---|",
    ]
    seeds_used: list[int] = []
    for param in auc_a:
        seeds = sorted(set(auc_a[param]) & set(auc_b.get(param, {})))
        if not seeds:
            raise SystemExit(f"{folder_a} {algo_a} and {folder_b} {algo_b} share no seed of {param}")
        seeds_used = seeds
        a = [auc_a[param][s] for s in seeds]
        b = [auc_b[param][s] for s in seeds]
        diffs = [y - x for x, y in zip(a, b, strict=True)]
        mean = sum(diffs) / len(diffs)
        interval = "—"
        if len(diffs) >= 2:
            lo, hi = bootstrap_mean_ci(diffs)
            interval = f"[{lo:+.3f}, {hi:+.3f}]"
        lines.append(
            f"| {param} | {' '.join(map(str, seeds))} | {' / '.join(f'{v:.3f}' for v in a)} "
            f"| {' / '.join(f'{v:.3f}' for v in b)} | {mean:+.3f} | {interval} |"
        )
    nom_a, nom_b = _nominal(folder_a, algo_a), _nominal(folder_b, algo_b)
    lines.append(
        f"| nominal median | {' '.join(map(str, seeds_used))} | {' / '.join(f'{nom_a[s]:.0f}' for s in seeds_used)} "
        f"| {' / '.join(f'{nom_b[s]:.0f}' for s in seeds_used)} | | |"
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    """Command line: ``pair_folders.py FOLDER_A ALGO_A FOLDER_B ALGO_B [LABEL_A LABEL_B]``."""
    if len(sys.argv) not in (5, 7):
        raise SystemExit(__doc__)
    labels = sys.argv[5:7] if len(sys.argv) == 7 else [None, None]
    print(pair_table(Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3]), sys.argv[4], *labels), end="")


if __name__ == "__main__":
    main()
