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
            "seed_curves.csv",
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


def _csv_rows(path: Path) -> list[dict[str, str]]:
    import csv

    with path.open() as fh:
        return list(csv.DictReader(fh))


def _results_section(name: str) -> str:
    text = (RESULTS.parents[1] / "RESULTS.md").read_text().replace("−", "-")
    start = text.index(f"<!-- SECTION:{name} -->")
    return text[start : text.index(f"<!-- END:{name} -->", start)]


def test_results_md_quotes_the_cartpole_regime_tables():
    """RESULTS.md's regime and ablation tables are transcribed from the committed CSVs: they must match."""
    folder = RESULTS / "cartpole_regime"
    section = _results_section("cartpole")
    regime = {(r["sigma"], r["epochs"], r["method"]): r for r in _csv_rows(folder / "regime.csv")}
    paired = {
        (r["sigma"], r["epochs"], r["pair"]): r
        for r in _csv_rows(folder / "paired.csv")
        if r["axis"] == "pole_mass"
    }
    checked = 0
    for sigma in ("0.01", "0.03", "0.1"):
        for epochs in ("50", "200"):
            cells = [
                f"{float(regime[(sigma, epochs, m)]['pole_mass_auc']):.3f} ± "
                f"{float(regime[(sigma, epochs, m)]['pole_mass_std']):.3f}"
                for m in ("uduc", "ensemble", "single", "uniform")
            ]
            for other in ("ensemble", "uniform"):
                p = paired[(sigma, epochs, f"uduc - {other}")]
                cells.append(
                    f"{float(p['mean_diff']):+.3f} [{float(p['ci_lo']):+.3f}, {float(p['ci_hi']):+.3f}]"
                )
            row = f"| {sigma} | {epochs} | " + " | ".join(cells) + " |"
            assert row in section, f"RESULTS.md lacks the regime row {row!r}"
            checked += 1
    for r in _csv_rows(folder / "ablations.csv"):
        if float(r["pole_mass_diff_vs_base"]) == 0.0:
            continue  # the base row itself
        auc = f"{float(r['pole_mass_auc']):.3f} ± {float(r['pole_mass_std']):.3f}"
        diff = (
            f"{float(r['pole_mass_diff_vs_base']):+.3f} "
            f"[{float(r['pole_mass_diff_lo']):+.3f}, {float(r['pole_mass_diff_hi']):+.3f}]"
        )
        assert f"| {auc} | {diff}" in section, (
            f"RESULTS.md lacks the ablation {r['ablation']}={r['x']}: {auc}, {diff}"
        )
        checked += 1
    assert checked == 6 + 9


def _tool(name: str = "study_table"):
    import importlib.util

    path = RESULTS.parents[1] / "tools" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_results_md_sweep_blocks_are_the_committed_reports():
    """Each study block of RESULTS.md is what ``tools/study_table.py`` prints from its committed folder."""
    tool = _tool()
    text = (RESULTS.parents[1] / "RESULTS.md").read_text()
    assert tool.BLOCKS, "no blocks registered"
    for name, marker in tool.BLOCKS.items():
        assert (RESULTS / name / "cells.jsonl").is_file(), f"{name} is not committed"
        a, b = tool.block(text, marker)
        assert text[a:b] == tool.table(RESULTS / name), (
            f"RESULTS.md's {marker} block is stale: rerun `python tools/study_table.py {name} {marker}`"
        )


def test_results_md_tau_pairs_block_is_the_committed_folders():
    """RESULTS.md's UDUC-temperature table is what ``tools/pair_folders.py`` prints from the two committed folders."""
    tool = _tool("pair_folders")
    text = (RESULTS.parents[1] / "RESULTS.md").read_text()
    a = text.index("<!-- tau-pairs -->\n") + len("<!-- tau-pairs -->\n")
    b = text.index("<!-- /tau-pairs -->")
    want = tool.pair_table(
        RESULTS / "study-v2-walker_stand",
        "uduc",
        RESULTS / "study-v2-walker_stand-tau0.5",
        "uduc",
        "τ 1",
        "τ 0.5",
    )
    assert text[a:b] == want


def test_pair_folders_pairs_by_seed(tmp_path: Path):
    """Seeds pair across folders (only the shared ones), and the difference is B − A."""
    tool = _tool("pair_folders")
    header = "algo,param,seed,n_values,robust_auc,complete\n"
    nominal = "algo,seed,n_episodes,median\n"
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "robust_auc_seeds.csv").write_text(
        header + "x,p,0,20,0.5,true\nx,p,1,20,0.6,true\nx,p,2,20,0.9,true\ny,p,0,20,0.1,true\n"
    )
    (tmp_path / "b" / "robust_auc_seeds.csv").write_text(header + "x,p,0,20,0.7,true\nx,p,1,20,0.7,true\n")
    (tmp_path / "a" / "nominal.csv").write_text(nominal + "x,0,10,800\nx,1,10,700\nx,2,10,600\n")
    (tmp_path / "b" / "nominal.csv").write_text(nominal + "x,0,10,500\nx,1,10,400\n")
    table = tool.pair_table(tmp_path / "a", "x", tmp_path / "b", "x")
    row = next(line for line in table.splitlines() if line.startswith("| p |"))
    assert "| 0 1 |" in row and "0.500 / 0.600" in row and "0.700 / 0.700" in row
    assert "+0.150" in row
    assert "800 / 700" in table and "500 / 400" in table


def test_study_answer_reads_the_standing_pairs(tmp_path: Path):
    """The reading's headline row gives each parameter's plain answer from ``paired_standing.csv``."""
    tool = _tool("study_answer")
    (tmp_path / "nominal.csv").write_text(
        "algo,seed,n_episodes,median\nnll,0,10,900\nnll,1,10,100\nuduc,0,10,800\nuduc,1,10,700\n"
    )
    head = "algo,baseline,param,threshold,n_standing_algo,n_standing_baseline,n_pairs,"
    head += "diff_mean,ci_lo,ci_hi,rel_diff_mean,rel_ci_lo,rel_ci_hi,answer\n"
    (tmp_path / "paired_standing.csv").write_text(
        head
        + "uduc,nll,thigh_length,600,2,1,3,0.1,0.05,0.15,0.2,0.1,0.3,yes\n"
        + "uduc,nll,torso_length,600,2,1,1,-0.1,nan,nan,-0.2,nan,nan,too few\n"
    )
    (tmp_path / "paired.csv").write_text(
        "algo,baseline,param,n_pairs,diff_mean,ci_lo,ci_hi\nuduc,nll,thigh_length,2,0.3,0.2,0.4\n"
    )
    (tmp_path / "robust_auc.csv").write_text(
        "algo,param,robust_auc_alt\nnll,thigh_length,0.1\nnll,torso_length,0.2\n"
        "uduc,thigh_length,0.3\nuduc,torso_length,0.4\n"
    )
    text = tool.answer(tmp_path)
    assert "MBPO 1/2 (seeds 0); MBPO+UDUC 2/2 (seeds 0, 1)" in text
    row = next(line for line in text.splitlines() if line.startswith("| MBPO+UDUC − MBPO |"))
    assert row == "| MBPO+UDUC − MBPO | yes (+0.100 [+0.050, +0.150], n=3) | too few (-0.100, n=1) |"
    assert "| MBPO+UDUC − MBPO | +0.300 [+0.200, +0.400] (n=2) | — |" in text
    assert "| MBPO+UDUC | 0.300 | 0.400 |" in text and "rliable" not in text


def test_results_md_study_v2_answer_is_the_committed_report():
    """RESULTS.md's study-v2 reading is what ``tools/study_answer.py`` prints from the committed folder."""
    tool = _tool("study_answer")
    text = (RESULTS.parents[1] / "RESULTS.md").read_text()
    checked = 0
    for task in ("walker_stand", "walker_walk"):
        marker = f"<!-- study-v2-answer:{task} -->\n"
        if marker not in text:
            continue
        a = text.index(marker) + len(marker)
        b = text.index(f"<!-- /study-v2-answer:{task} -->")
        assert text[a:b] == tool.answer(RESULTS / f"study-v2-{task}"), (
            f"stale: rerun `python tools/study_answer.py docs/results/study-v2-{task}`"
        )
        checked += 1
    assert checked >= 1
