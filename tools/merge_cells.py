"""Merge the finished cells of one sweep folder into another (e.g. a background run into the committed study).

Usage: ``python tools/merge_cells.py SOURCE_FOLDER TARGET_FOLDER``. Rows are keyed like the sweep's own
``cells.jsonl`` (:func:`sb3_uduc.evaluation.cell_store.cell_key`); a key already in the target is kept as it is
(first wins, as in the sweep). The target's ``sweep.json`` is left alone (a run with ``--algos fdiv`` writes a
narrower one). The target's tables and figures are then recomputed with ``eval --report-only``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from sb3_uduc.evaluation.cell_store import CellStore, read_rows


def merge(source: Path, target: Path) -> int:
    """Append the rows of ``source/cells.jsonl`` whose keys ``target/cells.jsonl`` lacks.

    :param source: the folder the cells come from
    :param target: the folder they go to (its ``cells.jsonl`` must exist)
    :return: how many rows were added
    """
    if not (target / "cells.jsonl").is_file():
        raise SystemExit(f"{target / 'cells.jsonl'} does not exist")
    store = CellStore(target / "cells.jsonl")
    before = len(store)
    for row in read_rows(source / "cells.jsonl"):
        store.append(row)  # a key already there is skipped
    return len(store) - before


def main() -> None:
    """Command line: ``merge_cells.py SOURCE TARGET``."""
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    source, target = Path(sys.argv[1]), Path(sys.argv[2])
    added = merge(source, target)
    print(f"{added} new rows from {source} into {target}")
    cmd = [sys.executable, "-m", "sb3_uduc", "eval", "--report-only", "--no-progress", "--out", str(target)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


if __name__ == "__main__":
    main()
