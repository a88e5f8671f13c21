"""Study v2's pre-registered reading, as Markdown, from a committed sweep folder's report files.

RESULTS.md's "Study v2" section fixed the reading before the first cell ran: the headline is the paired
per-seed Robust-AUC difference UDUC − X on the seeds where both policies stand (``paired_standing.csv``), with
the plain answer and the number of standing seeds of each learner; the secondary readings are the same pairs on
the Robust-AUC relative to each policy's own nominal return, the 10 % quantile curve's Robust-AUC, the pairs
over all seeds (``paired.csv``) and rliable's aggregate (``rliable.csv``). This prints them, in that order, so
that the tables in RESULTS.md are the committed files' (a test compares).

Usage: ``python tools/study_answer.py docs/results/study-v2-walker_stand``.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

LABELS = {"nll": "MBPO", "l2": "MBPO+L2", "fdiv": "MBPO+FDIV", "uduc": "MBPO+UDUC", "sac": "SAC"}
PARAMS = ("thigh_length", "torso_length", "joint_damping", "contact_friction")
SHORT = {
    "thigh_length": "thigh",
    "torso_length": "torso",
    "joint_damping": "damping",
    "contact_friction": "friction",
}


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _interval(mean: str, lo: str, hi: str) -> str:
    if math.isnan(float(mean)):
        return "—"
    if math.isnan(float(lo)):
        return f"{float(mean):+.3f}"
    return f"{float(mean):+.3f} [{float(lo):+.3f}, {float(hi):+.3f}]"


def _pair_label(algo: str, baseline: str) -> str:
    return f"{LABELS.get(algo, algo)} − {LABELS.get(baseline, baseline)}"


def _header(params: list[str]) -> list[str]:
    return [
        "| pair | " + " | ".join(SHORT.get(p, p) for p in params) + " |",
        "|---|" + "---|" * len(params),
    ]


def answer(folder: Path) -> str:
    """The reading's tables (see the module docstring).

    :param folder: a study-v2 sweep folder (``nominal.csv``, ``paired_standing.csv``, ``paired.csv``,
        ``robust_auc.csv``; ``rliable.csv`` when the ``[stats]`` extra wrote one)
    :return: Markdown, ending with a newline
    """
    nominal = _rows(folder / "nominal.csv")
    standing = [r for r in _rows(folder / "paired_standing.csv") if r["algo"] == "uduc"]
    params = [p for p in PARAMS if any(r["param"] == p for r in standing)]
    threshold = float(standing[0]["threshold"])
    algos = list(dict.fromkeys(r["algo"] for r in nominal))
    out = []
    seeds = []
    for a in algos:
        up = [r["seed"] for r in nominal if r["algo"] == a and float(r["median"]) >= threshold]
        total = sum(1 for r in nominal if r["algo"] == a)
        seeds.append(f"{LABELS.get(a, a)} {len(up)}/{total}" + (f" (seeds {', '.join(up)})" if up else ""))
    out.append(f"Standing seeds (nominal median ≥ {threshold:g}): " + "; ".join(seeds) + ".")
    out.append("")
    out.append(
        "**Headline**: paired Robust-AUC difference on the seeds where both stand (answer, mean [95 %], n):"
    )
    out.append("")
    pairs = list(dict.fromkeys((r["algo"], r["baseline"]) for r in standing))
    cell_formats = (
        lambda r: f"{r['answer']} ({_interval(r['diff_mean'], r['ci_lo'], r['ci_hi'])}, n={r['n_pairs']})",
        lambda r: f"{_interval(r['rel_diff_mean'], r['rel_ci_lo'], r['rel_ci_hi'])} (n={r['n_pairs']})",
    )
    for i, cell in enumerate(cell_formats):
        if i:
            out.append("Secondary, the same seeds, Robust-AUC relative to each policy's own nominal return:")
            out.append("")
        out += _header(params)
        for a, b in pairs:
            rows = {x["param"]: x for x in standing if (x["algo"], x["baseline"]) == (a, b)}
            out.append(f"| {_pair_label(a, b)} | " + " | ".join(cell(rows[p]) for p in params) + " |")
        out.append("")
    out.append("Secondary, all seeds (`paired.csv`):")
    out.append("")
    out += _header(params)
    paired = _rows(folder / "paired.csv")
    for a, b in [(a, b) for a, b in dict.fromkeys((r["algo"], r["baseline"]) for r in paired)]:
        cells = []
        for p in params:
            r = next((x for x in paired if (x["algo"], x["baseline"], x["param"]) == (a, b, p)), None)
            cells.append(
                "—"
                if r is None
                else f"{_interval(r['diff_mean'], r['ci_lo'], r['ci_hi'])} (n={r['n_pairs']})"
            )
        out.append(f"| {_pair_label(a, b)} | " + " | ".join(cells) + " |")
    out.append("")
    out.append("Secondary, Robust-AUC of the 10 % quantile curve (episodes pooled over seeds):")
    out.append("")
    out.append("| learner | " + " | ".join(SHORT.get(p, p) for p in params) + " |")
    out.append("|---|" + "---|" * len(params))
    auc = _rows(folder / "robust_auc.csv")
    for a in algos:
        vals = {r["param"]: float(r["robust_auc_alt"]) for r in auc if r["algo"] == a}
        out.append(f"| {LABELS.get(a, a)} | " + " | ".join(f"{vals[p]:.3f}" for p in params) + " |")
    rl = folder / "rliable.csv"
    if rl.is_file():
        rows = _rows(rl)
        out.append("")
        iqm = [
            f"{LABELS.get(r['algo'], r['algo'])} {float(r['value']):.3f} "
            f"[{float(r['ci_low']):.3f}, {float(r['ci_high']):.3f}]"
            for r in rows
            if r["statistic"] == "iqm"
        ]
        poi = [
            f"P({LABELS.get(r['algo'], r['algo'])} > {LABELS.get(r['baseline'], r['baseline'])}) "
            f"{float(r['value']):.2f} [{float(r['ci_low']):.2f}, {float(r['ci_high']):.2f}]"
            for r in rows
            if r["statistic"] == "probability_of_improvement"
        ]
        out.append(
            "Secondary, rliable over the four parameters (all seeds): IQM of the per-seed Robust-AUC "
            + "; ".join(iqm)
            + "."
        )
        out.append("Probability of improvement: " + "; ".join(poi) + ".")
    return "\n".join(out) + "\n"


def main() -> None:
    """Command line: ``study_answer.py FOLDER``."""
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    print(answer(Path(sys.argv[1])), end="")


if __name__ == "__main__":
    main()
