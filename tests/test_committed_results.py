"""The numbers in RESULTS.md come from committed cells: recompute each committed study's tables and compare.

Every folder ``docs/results/<name>/`` holding a ``cells.jsonl`` (committed without model zips) with a sweep's
``sweep.json`` or a cart-pole regime study's ``regime.json`` is copied to a temporary folder, its tables are
recomputed with ``python -m sb3_uduc eval --report-only`` or ``python -m sb3_uduc cartpole-regime
--report-only`` (the same paths as ``make results``), and every table file must come out byte-identical to the
committed one. A hand-edited table, or a report change that alters the committed numbers, fails here.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
#: settings file -> (report command after ``python -m sb3_uduc``, the table files it writes); figures are not
#: compared (their bytes depend on matplotlib).
KINDS = {
    "sweep.json": (
        ["eval", "--report-only", "--no-progress"],
        (
            "summary.csv",
            "robust_auc.csv",
            "robust_auc_seeds.csv",
            "paired.csv",
            "nominal.csv",
            "robust_auc.md",
        ),
    ),
    "regime.json": (
        ["cartpole-regime", "--report-only"],
        ("regime.csv", "paired.csv", "ablations.csv", "regime.md"),
    ),
}
FOLDERS = sorted(p.parent for p in RESULTS.glob("*/cells.jsonl"))


def test_the_walker_study_is_committed():
    names = [f.name for f in FOLDERS]
    assert "study-walker_stand" in names, f"committed sweep folders: {names}"


@pytest.mark.parametrize("folder", FOLDERS, ids=[f.name for f in FOLDERS])
def test_committed_tables_are_recomputed_identically(folder: Path, tmp_path: Path):
    kinds = [k for k in KINDS if (folder / k).is_file()]
    assert len(kinds) == 1, f"{folder}: needs one of {', '.join(KINDS)} to recompute the tables"
    args, tables = KINDS[kinds[0]]
    work = tmp_path / folder.name
    work.mkdir()
    for name in ("cells.jsonl", kinds[0]):
        shutil.copy(folder / name, work / name)
    cmd = [sys.executable, "-m", "sb3_uduc", *args, "--out", str(work)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    compared = 0
    for name in tables:
        if not (folder / name).exists():
            continue
        assert (work / name).read_text() == (folder / name).read_text(), f"{folder.name}/{name} differs"
        compared += 1
    assert compared >= 3, f"{folder}: expected its committed tables ({', '.join(tables)})"
