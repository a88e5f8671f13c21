"""Atomic file writes of the sweep (temporary file in the same folder, fsync, ``os.replace``).

A kill in the middle of a write leaves the old file or the new one, never a torn one: the tables of
:func:`sb3_uduc.evaluation.report.write_report`, ``sweep.json`` and the trained models (``models/*.zip``; a
leftover ``models/.*.tmp`` of a killed write is removed by the next
:func:`~sb3_uduc.evaluation.sweep.run_sweep`).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text"]


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically (temporary file in the same folder, fsync, ``os.replace``).

    :param path: destination
    :param text: content
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write a binary file atomically (temporary file in the same folder, fsync, ``os.replace``).

    :param path: destination
    :param data: content
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
