"""The results file of a sweep: one JSON line per finished cell (``cells.jsonl``), keyed by :func:`cell_key`.

The driver is the only writer (:class:`CellStore`): one line per finished cell, appended with flush + fsync,
so a killed sweep leaves at worst one torn last line, which :class:`CellStore` drops on the next start.
:func:`read_rows` reads a file without repairing it (safe while a sweep is appending to it).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

__all__ = ["CellStore", "cell_key", "read_rows"]


def cell_key(row: Mapping[str, Any]) -> str:
    """Identity of a cell, from a payload or a result row.

    :param row: a dict with ``kind``, ``algo``, ``seed`` and, for evaluation cells, ``env_id``
    :return: ``"train/<algo>/<seed>"`` or ``"eval/<algo>/<seed>/<env_id>"``
    """
    if row["kind"] == "train":
        return f"train/{row['algo']}/{row['seed']}"
    return f"eval/{row['algo']}/{row['seed']}/{row['env_id']}"


def _parse_rows(data: bytes) -> tuple[dict[str, dict[str, Any]], int]:
    """Rows of a ``cells.jsonl`` (first of a key wins) and the end of its last complete, valid line."""
    rows: dict[str, dict[str, Any]] = {}
    good_end = 0
    pos = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        if nl < 0:
            break  # torn last line: no newline
        line = data[pos:nl]
        try:
            row = json.loads(line) if line.strip() else None
        except json.JSONDecodeError:
            # A garbled line in the middle cannot come from a kill; stop trusting the rest.
            break
        if row is not None:
            rows.setdefault(cell_key(row), row)
        pos = good_end = nl + 1
    return rows, good_end


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``cells.jsonl``, read only (a torn last line is skipped, the file is not repaired: safe
    while a sweep is appending to it).

    :param path: the file
    :return: the rows, in key order
    :raises FileNotFoundError: when the file does not exist
    """
    rows, _ = _parse_rows(Path(path).read_bytes())
    return [rows[k] for k in sorted(rows)]


class CellStore:
    """Append-only JSONL file of finished cells (one complete line per cell; the driver is the only writer).

    On open, rows already there are loaded; a torn last line (a kill in the middle of a write) is cut off
    so that the next append starts on a clean line. Rows with a key seen before are ignored (first wins).

    :param path: the ``cells.jsonl`` file (created when missing)
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rows: dict[str, dict[str, Any]] = {}
        self.repaired = False
        self._load()

    def _load(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        self.rows, good_end = _parse_rows(data)
        if good_end < len(data):
            with open(self.path, "r+b") as fh:
                fh.truncate(good_end)
                fh.flush()
                os.fsync(fh.fileno())
            self.repaired = True

    def __contains__(self, key: object) -> bool:
        return key in self.rows

    def __len__(self) -> int:
        return len(self.rows)

    def append(self, row: Mapping[str, Any]) -> None:
        """Record one finished cell (one line, flushed and fsync-ed before returning).

        :param row: the result row (JSON-serializable)
        """
        key = cell_key(row)
        if key in self.rows:
            return
        line = json.dumps(row, sort_keys=True, separators=(",", ":")) + "\n"
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
        self.rows[key] = dict(row)

    def of_kind(self, kind: str) -> Iterable[dict[str, Any]]:
        """Rows of one kind, in key order.

        :param kind: ``"train"`` or ``"eval"``
        :return: the rows
        """
        return (self.rows[k] for k in sorted(self.rows) if self.rows[k]["kind"] == kind)
