"""The results folder of a sweep: one driver at a time (:func:`folder_lock`), only cells of the same settings.

A folder holds ``cells.jsonl`` (:class:`~sb3_uduc.evaluation.cell_store.CellStore`), ``models/`` and
``sweep.json``; :func:`check_folder` refuses to resume a folder whose cells were computed with other settings
(:class:`SweepMismatchError`) and then records this sweep's settings in ``sweep.json``; :func:`folder_lock`
refuses a second driver in the same folder (:class:`SweepLockedError`).
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sb3_uduc.evaluation.atomic_files import atomic_write_text
from sb3_uduc.evaluation.cell_store import CellStore
from sb3_uduc.evaluation.plan import SweepPlan, effective_hyperparams, sweep_fingerprint

__all__ = ["SweepLockedError", "SweepMismatchError", "check_folder", "folder_lock"]


class SweepMismatchError(ValueError):
    """The results folder holds a sweep whose cells were computed with different settings."""


def check_folder(out: Path, plan: SweepPlan, store: CellStore) -> None:
    """Refuse a folder whose cells were computed with other settings; then record this sweep's in ``sweep.json``.

    The DR ranges only shape the training cells of the DR algorithms: a folder with no such cell accepts any
    ranges (e.g. a folder holding a study's nominal cells, which a ``dr`` sweep then reuses), and a sweep
    without DR algorithms keeps the folder's recorded ranges.

    :param out: the results folder
    :param plan: the sweep plan
    :param store: the folder's finished cells
    :raises SweepMismatchError: when the folder's fingerprint, a finished training cell's hyperparameters or
        DR ranges differ from the plan's, or a finished training cell's model file is missing while some of its
        evaluation cells are not finished
    """
    meta_path = out / "sweep.json"
    fp = sweep_fingerprint(plan)
    if meta_path.exists():
        old = json.loads(meta_path.read_text()).get("fingerprint", {})
        if "dr_ranges" in old and "dr_ranges" not in fp:
            fp["dr_ranges"] = old["dr_ranges"]  # no DR cell runs now: keep the folder's ranges on record
        elif old.get("dr_ranges") != fp.get("dr_ranges") and not any(
            row.get("randomize") for row in store.of_kind("train")
        ):
            old = {**old, "dr_ranges": fp.get("dr_ranges")}  # no DR cell computed yet: nothing to mismatch
        diff = sorted(k for k in set(old) | set(fp) if old.get(k) != fp.get(k))
        if diff:
            details = "; ".join(f"{k}: folder has {old.get(k)!r}, now {fp.get(k)!r}" for k in diff)
            raise SweepMismatchError(
                f"{out} holds a sweep with different settings ({details}); "
                "use a new --out folder, or the same settings to resume"
            )
    for key, payload in plan.train.items():
        row = store.rows.get(key)
        if row is None:
            continue
        if row["kwargs"] != payload["kwargs"] or row["timesteps"] != payload["timesteps"]:
            raise SweepMismatchError(
                f"{out}: training cell {key} was trained with other hyperparameters "
                f"(timesteps {row['timesteps']} vs {payload['timesteps']}; kwargs {row['kwargs']} vs "
                f"{payload['kwargs']}); the zoo config changed? Use a new --out folder"
            )
        if row.get("randomize") != payload.get("randomize"):
            raise SweepMismatchError(
                f"{out}: training cell {key} was trained with other DR ranges (folder: "
                f"{row.get('randomize')}, now: {payload.get('randomize')}); use a new --out folder"
            )
        if not (out / row["model"]).is_file() and _needs_model(plan, store, payload):
            raise SweepMismatchError(
                f"{out}: training cell {key} is recorded as finished but {row['model']} is missing and "
                "some of its evaluation cells are not; restore it or delete its line from cells.jsonl"
            )
    meta = {"fingerprint": fp, "config": plan.config.to_dict(), "hyperparams": effective_hyperparams(plan)}
    atomic_write_text(meta_path, json.dumps(meta, indent=2, sort_keys=True) + "\n")


def _needs_model(plan: SweepPlan, store: CellStore, train_payload: dict[str, Any]) -> bool:
    """Whether an evaluation cell of this sweep still needs the model a finished training cell saved.

    A folder restored from committed cells (``cells.jsonl`` without the model zips, e.g. ``docs/results/``) can
    then be resumed: models whose evaluations are all recorded are not needed again.
    """
    algo, seed = train_payload["algo"], train_payload["seed"]
    return any(
        p["algo"] == algo and p["seed"] == seed and key not in store.rows for key, p in plan.evals.items()
    )


class SweepLockedError(RuntimeError):
    """Another sweep process is running in the same results folder."""


@contextlib.contextmanager
def folder_lock(out: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``out/.lock`` (released by the OS if the process dies).

    :param out: the results folder (it exists)
    :raises SweepLockedError: when another process holds the lock
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no protection against two drivers
        yield
        return
    with open(out / ".lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepLockedError(
                f"another sweep is running in {out}; wait for it or use another --out"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
