"""Print ``closed_loop.csv`` as one markdown table per setting: mean (min) episode reward per controller and length.

Usage::

    .venv/bin/python benchmarks/cartpole_length/summarize.py [path/to/closed_loop.csv]
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path


def main(path: Path) -> None:
    """Print the tables.

    :param path: the closed-loop CSV
    """
    rows = list(csv.DictReader(path.open()))
    settings: dict[str, list[dict[str, str]]] = defaultdict(list)
    for row in rows:
        settings[row["setting"]].append(row)
    for name, group in settings.items():
        lengths = sorted({float(r["pole_length"]) for r in group})
        controllers = list(dict.fromkeys(r["controller"] for r in group))
        print(
            f"\n{name} (episodes per cell: {group[0]['episodes']}; mean reward, min in brackets; Nx: N of the falls were the cart leaving |x| <= x_limit)"
        )
        print("| controller | " + " | ".join(f"l={v:g}" for v in lengths) + " |")
        print("|---" * (len(lengths) + 1) + "|")
        for ctrl in controllers:
            cells = []
            for v in lengths:
                match = [r for r in group if r["controller"] == ctrl and float(r["pole_length"]) == v]
                if not match:
                    cells.append("")
                    continue
                r = match[-1]
                xs = int(r.get("falls_by_x_limit") or 0)
                cells.append(f"{float(r['mean_reward']):.0f} ({r['min_reward']})" + (f" {xs}x" if xs else ""))
            print(f"| {ctrl} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent / "closed_loop.csv")
