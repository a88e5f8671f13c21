"""Rewrite RESULTS.md's walker study table (between ``<!-- study-table -->`` and ``<!-- /study-table -->``).

Usage: ``python tools/study_table.py`` after ``tools/merge_cells.py`` (or ``make results``) has recomputed
``docs/results/study-walker_stand/robust_auc.md``. The block lists every training cell of the committed
``cells.jsonl`` (nominal median return, wall time and the host it ran on) and then the recomputed report.
"""

from __future__ import annotations

import json
import re
import statistics
from pathlib import Path

from sb3_uduc.envs import TASKS

ROOT = Path(__file__).resolve().parent.parent
FOLDER = ROOT / "docs" / "results" / "study-walker_stand"
# The host each training cell ran on, as RESULTS.md's "Where the cells are" list names them (seed 0: the 12-15
# host, no note). Add a row when a cell runs on another machine or day.
HOSTS = {
    ("uduc", 1): "2026-12-21 host",
    ("nll", 1): "2026-12-21 host",
    ("sac", 1): "2026-12-21 host",
    ("nll", 2): "2026-12-22 host",
    ("uduc", 2): "2026-12-22 host",
    ("fdiv", 0): "2026-12-22 host",
    ("fdiv", 1): "2026-12-22 host",
    ("sac", 2): "2026-12-22 host",
    ("fdiv", 2): "2026-12-22 Zen 3 host",
    ("l2", 1): "2026-12-22 Zen 3 host",
    ("l2", 2): "2026-12-22 Zen 3 host",
}


def table() -> str:
    """The markdown block, recomputed from the committed cells and report.

    :return: the text between the two markers
    """
    rows = [json.loads(line) for line in (FOLDER / "cells.jsonl").read_text().splitlines() if line.strip()]
    train = [r for r in rows if r["kind"] == "train"]
    n_eval = sum(r["kind"] == "eval" for r in rows)
    cfg = json.loads((FOLDER / "sweep.json").read_text())["config"]
    n_train = len(cfg["algos"]) * len(cfg["seeds"])  # the planned cells, from the study's own config
    n_params = len(cfg["params"] or TASKS[cfg["task"]].params)  # [] = every parameter of the task
    lines = [
        f"Cells finished: {len(train)} of {n_train} training and {n_eval} of {n_train * n_params * cfg['grid_points']} evaluation cells.",
        "",
        "| training cell | nominal median return | wall |",
        "| --- | ---: | ---: |",
    ]
    for r in train:
        host = HOSTS.get((r["algo"], r["seed"]))
        wall = f"{round(r['wall_s'] / 60)} min" + (f" ({host})" if host else "")
        lines.append(
            f"| {r['algo']} seed {r['seed']} | {statistics.median(r['nominal_rewards']):.0f} | {wall} |"
        )
    report = (FOLDER / "robust_auc.md").read_text().strip()
    report = re.sub(r"^### ", "#### ", report, flags=re.M)
    lines += [
        "",
        "The report recomputed from these cells (`docs/results/study-walker_stand/robust_auc.md`):",
        "",
    ]
    return "\n".join(lines) + "\n" + report + "\n"


def main() -> None:
    """Rewrite the block in RESULTS.md."""
    path = ROOT / "RESULTS.md"
    text = path.read_text()
    start, end = "<!-- study-table -->\n", "<!-- /study-table -->"
    a, b = text.index(start) + len(start), text.index(end)
    path.write_text(text[:a] + table() + text[b:])
    print(f"rewrote the study table of {path}")


if __name__ == "__main__":
    main()
