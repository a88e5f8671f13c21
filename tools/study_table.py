"""Rewrite a committed sweep's table in RESULTS.md (between ``<!-- MARKER -->`` and ``<!-- /MARKER -->``).

Usage: ``python tools/study_table.py [FOLDER MARKER]`` after ``tools/merge_cells.py`` (or ``make results``) has
recomputed ``docs/results/FOLDER/robust_auc.md``; without arguments every block of :data:`BLOCKS` is rewritten
(the walker study, the domain-randomization comparisons). The block lists every training cell of the committed
``cells.jsonl`` (nominal median return, wall time and the host it ran on) and then the recomputed report.
``tests/test_committed_results.py`` checks that RESULTS.md's blocks are what this prints.
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from pathlib import Path

from sb3_uduc.envs import TASKS

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"
#: committed sweep folder -> the RESULTS.md marker of its block
BLOCKS = {
    "study-walker_stand": "study-table",
    "dr-walker_stand": "dr-table",
    "dr-wide-walker_stand": "dr-wide-table",
}
# The host each training cell ran on, as RESULTS.md's "Where the cells are" list names them (seed 0: the 12-15
# host, no note); cells record no host. Add a row when a cell runs on another machine or day. The keys hold for
# every folder: the DR folders copy the study's cells, and the narrow and wide DR cells of a seed ran on the same
# host (key by folder too once they do not).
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
    ("nll-dr", 0): "2026-12-22 Zen 3 host",
    ("uduc-dr", 0): "2026-12-22 Zen 3 host",
    ("uduc-dr", 1): "2026-12-22 Zen 3 host",
    ("sac-dr", 0): "2026-12-22 Zen 3 host",
    ("sac-dr", 1): "2026-12-22 Zen 3 host",
    ("sac-dr", 2): "2026-12-22 Zen 3 host",
    ("nll-dr", 1): "2026-12-22 Zen 3 host",
    ("nll-dr", 2): "2026-12-22 Zen 3 host",
    ("uduc-dr", 2): "2026-12-22 Zen 3 host",
}


def table(folder: Path) -> str:
    """The markdown block, recomputed from the committed cells and report.

    :param folder: the committed sweep folder (``docs/results/<name>``)
    :return: the text between the two markers
    """
    rows = [json.loads(line) for line in (folder / "cells.jsonl").read_text().splitlines() if line.strip()]
    train = [r for r in rows if r["kind"] == "train"]
    n_eval = sum(r["kind"] == "eval" for r in rows)
    cfg = json.loads((folder / "sweep.json").read_text())["config"]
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
    report = (folder / "robust_auc.md").read_text().strip()
    report = re.sub(r"^### ", "#### ", report, flags=re.M)
    lines += [
        "",
        f"The report recomputed from these cells (`docs/results/{folder.name}/robust_auc.md`):",
        "",
    ]
    return "\n".join(lines) + "\n" + report + "\n"


def block(text: str, marker: str) -> tuple[int, int]:
    """Where the block of ``marker`` lies in RESULTS.md's text.

    :param text: RESULTS.md's text
    :param marker: the block's marker, e.g. ``"dr-table"``
    :return: the start and end offsets of the text between the two markers
    :raises SystemExit: when the markers are missing
    """
    start, end = f"<!-- {marker} -->\n", f"<!-- /{marker} -->"
    if start not in text or end not in text:
        raise SystemExit(f"RESULTS.md has no {start.strip()} ... {end} block")
    return text.index(start) + len(start), text.index(end)


def main() -> None:
    """Rewrite the block(s) in RESULTS.md."""
    args = sys.argv[1:]
    if len(args) not in (0, 2):
        raise SystemExit(__doc__)
    pairs = [(args[0], args[1])] if args else list(BLOCKS.items())
    path = ROOT / "RESULTS.md"
    for name, marker in pairs:
        text = path.read_text()
        a, b = block(text, marker)
        path.write_text(text[:a] + table(RESULTS / name) + text[b:])
        print(f"rewrote the {marker} block of {path} from {RESULTS / name}")


if __name__ == "__main__":
    main()
