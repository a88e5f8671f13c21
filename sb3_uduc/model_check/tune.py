"""The paper's coefficient protocol, automated: a model-level screen, then an RL confirmation against MBPO.

The paper tunes each regularizer "by increasing [its coefficient] until the control performance on the
nominal environment drops" (Sec. 5) and names automating it as future work. The decision rule, fixed before
any run (docs/model_check.md):

1. **Screen** (:func:`screen`, on a model-level check's rows: same data, same fit seeds). A coefficient is
   *inert* when its ensemble is indistinguishable from NLL's: both the perturbed-set disagreement and the
   best member's error are within ``max(min_effect, 2 x NLL's own seed-to-seed difference)`` of NLL's (paired
   by fit seed, mean over the perturbed sets). It *degrades* the nominal fit when its nominal held-out R^2 is
   more than ``r2_tolerance`` below NLL's. Candidates are the coefficients that are neither.
2. **RL confirmation** (:func:`confirm`): the candidates, largest first, each trained with the learner's CPU
   zoo entry on ``seeds`` beside MBPO (``nll``) on the same seeds; the nominal return is the median of
   deterministic episodes on seeded starts. A candidate is *not below MBPO beyond the seed noise* unless the
   upper end of the bootstrap interval of the mean paired difference (candidate - MBPO) is below 0.
3. **Choice**: the largest such candidate (the first accepted: smaller ones are not run).

Everything is resumable: screen rows in the check's ``rows.jsonl``, RL cells in ``rl_cells.jsonl``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from sb3_uduc.model_check.check import LossSetting, host_record, parse_setting, read_rows
from sb3_uduc.model_check.summary import summarize

__all__ = ["RLResult", "ScreenResult", "confirm", "rl_cells", "screen"]


@dataclass(frozen=True)
class ScreenResult:
    """One coefficient's screen.

    :param setting: the loss setting's key
    :param reg_coef: its coefficient
    :param disagreement_ratio: perturbed-set disagreement / NLL's (paired by seed, mean)
    :param best_member_mse_ratio: best member's perturbed-set error / NLL's
    :param d_nominal_r2: nominal held-out R^2 minus NLL's
    :param threshold_disagreement: how far from 1 the disagreement ratio must be to count
    :param threshold_best_member: the same for the best member's error
    :param active: not inert
    :param degraded: the nominal fit dropped by more than the tolerance
    :param failed: fits that diverged (non-finite loss)
    """

    setting: str
    reg_coef: float
    disagreement_ratio: float
    best_member_mse_ratio: float
    d_nominal_r2: float
    threshold_disagreement: float
    threshold_best_member: float
    active: bool
    degraded: bool
    failed: int = 0

    @property
    def candidate(self) -> bool:
        """Active, not degrading and no diverged fit: goes on to the RL confirmation."""
        return self.active and not self.degraded and self.failed == 0

    @property
    def verdict(self) -> str:
        """``"candidate"``, ``"inert"``, ``"degrades"`` or ``"diverged"``."""
        if self.failed:
            return "diverged"
        if self.degraded:
            return "degrades"
        return "candidate" if self.active else "inert"


def _seed_noise(rows: Sequence[Mapping[str, Any]], baseline: str, metric: str) -> float:
    """Largest relative difference of ``metric`` (mean over perturbed sets) between two baseline fit seeds."""
    values = []
    for r in rows:
        if r["setting"] == baseline and "sets" in r:
            sets = [s[metric] for n, s in r["sets"].items() if n != "nominal"]
            if sets:
                values.append(float(np.mean(sets)))
    pairs = [abs(a / b - 1.0) for a, b in combinations(values, 2) if b != 0]
    pairs += [abs(b / a - 1.0) for a, b in combinations(values, 2) if a != 0]
    return max(pairs) if pairs else 0.0


def screen(
    rows: Sequence[Mapping[str, Any]],
    loss: str,
    uduc_tau: float = 1.0,
    nll_reduction: str = "mean",
    r2_tolerance: float = 0.02,
    min_effect: float = 0.05,
) -> list[ScreenResult]:
    """The screen's verdict for every coefficient of ``loss`` in a check's rows (the rule in the module doc).

    :param rows: the check's rows (with NLL's rows of the same reduction)
    :param loss: ``"l2"``, ``"fdiv"`` or ``"uduc"``
    :param uduc_tau: which of UDUC's temperatures
    :param nll_reduction: which NLL reduction
    :param r2_tolerance: the largest accepted drop of the nominal held-out R^2
    :param min_effect: the smallest relative change that counts as a difference
    :return: one result per coefficient, ascending
    """
    baseline = LossSetting("nll", nll_reduction=nll_reduction).key
    if not any(r["setting"] == baseline and "sets" in r for r in rows):
        raise ValueError(
            f"the screen needs {baseline!r} fits in the rows (the baseline); run the check with it"
        )
    thr_d = max(min_effect, 2.0 * _seed_noise(rows, baseline, "disagreement"))
    thr_e = max(min_effect, 2.0 * _seed_noise(rows, baseline, "best_member_mse"))
    summary = {s["setting"]: s for s in summarize(rows)}
    out = []
    for key, s in summary.items():
        setting = parse_setting(key)
        if (setting.loss, setting.uduc_tau, setting.nll_reduction) != (loss, float(uduc_tau), nll_reduction):
            continue
        d, e, r2 = s["disagreement_ratio"], s["best_member_mse_ratio"], s["d_nominal_r2"]
        finite = all(np.isfinite(v) for v in (d, e, r2))
        out.append(
            ScreenResult(
                setting=key,
                reg_coef=setting.reg_coef,
                disagreement_ratio=float(d),
                best_member_mse_ratio=float(e),
                d_nominal_r2=float(r2),
                threshold_disagreement=thr_d,
                threshold_best_member=thr_e,
                active=finite and (abs(d - 1.0) > thr_d or abs(e - 1.0) > thr_e),
                degraded=(not finite) or r2 < -r2_tolerance,
                failed=int(s["failed"]),
            )
        )
    return sorted(out, key=lambda r: r.reg_coef)


@dataclass
class RLResult:
    """The RL confirmation of one candidate.

    :param setting: the candidate's key
    :param returns: seed -> nominal median return
    :param baseline_returns: seed -> MBPO's nominal median return
    :param diffs: paired differences (candidate - MBPO), by seed
    :param interval: bootstrap interval of their mean (``None`` with fewer than 2 seeds)
    :param accepted: not below MBPO beyond the seed noise
    """

    setting: str
    returns: dict[int, float] = field(default_factory=dict)
    baseline_returns: dict[int, float] = field(default_factory=dict)
    diffs: list[float] = field(default_factory=list)
    interval: tuple[float, float] | None = None
    accepted: bool | None = None


#: The RL cells' training curve: every 2,000 env steps, 10 deterministic episodes (the ``study-v2`` presets').
RL_CURVE_FREQ = 2000
RL_CURVE_EPISODES = 10


def rl_cells(path: str | Path) -> dict[tuple[str, int], dict[str, Any]]:
    """The finished RL cells of ``rl_cells.jsonl``.

    :param path: the file
    :return: ``(setting key, seed) -> row``
    """
    return {(r["setting"], int(r["seed"])): r for r in read_rows(path)}


def _train_cell(
    setting: LossSetting,
    env_id: str,
    seed: int,
    timesteps: int,
    episodes: int,
    variant: str,
    models: Path,
    runs: Sequence[Mapping[str, Any]] | Callable[[], Sequence[Mapping[str, Any]]] = (),
) -> dict[str, Any]:
    """Train one RL cell, or import it from a run that trained it already.

    :param setting: the loss setting
    :param env_id: the nominal task
    :param seed: training seed
    :param timesteps: env steps
    :param episodes: deterministic nominal episodes
    :param variant: zoo variant of the learner's settings
    :param models: folder of the cells' zips
    :param runs: the runs to import from (:func:`~sb3_uduc.evaluation.imported_runs.read_runs`), or a function
        returning them, called for this cell: a tuner that runs for hours sees the runs that finished meanwhile
    """
    from sb3_uduc.evaluation.algorithm_hyperparams import resolve_hyperparams
    from sb3_uduc.evaluation.algorithms import get_algorithm
    from sb3_uduc.evaluation.cells import run_train_cell
    from sb3_uduc.evaluation.episodes import nominal_seed, train_curve_seed
    from sb3_uduc.evaluation.imported_runs import find_run, import_train_cell

    overrides: dict[str, Any] = {}
    if setting.loss != "nll":
        overrides["reg_coef"] = setting.reg_coef
    if setting.loss == "uduc":
        overrides["uduc_tau"] = setting.uduc_tau
    if setting.nll_reduction != "mean":
        overrides["trainer_kwargs"] = {"nll_reduction": setting.nll_reduction}
    kwargs, _ = resolve_hyperparams(setting.loss, env_id, variant, overrides)
    name = f"{setting.key.replace(':', '_')}-seed{seed}.zip"
    payload = {
        "algo": setting.loss,
        "seed": int(seed),
        "env_id": env_id,
        "class_path": get_algorithm(setting.loss).class_path,
        "kwargs": kwargs,
        "timesteps": int(timesteps),
        "model_path": str((models / name).resolve()),
        "model_relpath": f"models/{name}",
        "nominal_episodes": int(episodes),
        "nominal_seed": nominal_seed(0, int(seed)),
        # a training curve as the sweep's study presets record one, so that the sweep can import the cell
        "train_eval_freq": RL_CURVE_FREQ,
        "train_eval_episodes": RL_CURVE_EPISODES,
        "train_eval_seed": train_curve_seed(0, int(seed)),
    }
    if callable(runs):
        runs = runs()
    run = find_run(runs, payload) if runs else None
    row = run_train_cell(payload) if run is None else import_train_cell(payload, run)
    return {"setting": setting.key, "nominal_median": float(np.median(row["nominal_rewards"])), **row}


def confirm(
    candidates: Sequence[LossSetting],
    env_id: str,
    seeds: Sequence[int],
    out: str | Path,
    timesteps: int = 20_000,
    episodes: int = 10,
    variant: str = "cpu",
    confidence: float = 0.95,
    on_cell: Callable[[dict[str, Any]], None] | None = None,
    train_cell: Callable[..., dict[str, Any]] | None = None,
    poll_s: float = 30.0,
    import_runs: Sequence[str | Path] = (),
) -> tuple[list[RLResult], LossSetting | None]:
    """Train the candidates (largest coefficient first) and MBPO on matched seeds until one is accepted.

    Several processes may run it on the same ``out`` (e.g. one per core): each cell is claimed by one
    (``claims/``), and a process whose remaining cells are all claimed waits for them.

    :param candidates: the screen's candidates
    :param env_id: the nominal task
    :param seeds: training seeds (>= 2, for the seed noise)
    :param out: folder of ``rl_cells.jsonl`` and ``models/``
    :param timesteps: env steps per training run
    :param episodes: deterministic nominal episodes per run
    :param variant: zoo variant of the learner's settings
    :param confidence: of the bootstrap interval
    :param on_cell: called with each new cell's row
    :param train_cell: the training function (tests pass a cheap one); default: a real training run
    :param poll_s: how often to look whether cells that other processes run have finished
    :param import_runs: ``runs.jsonl`` files of the sample-efficiency benchmark: a cell one of their runs
        trained already (same settings, seed, steps) is copied from it and evaluated, not trained again
        (:mod:`~sb3_uduc.evaluation.imported_runs`; only with the default ``train_cell``); the files are read
        again before each cell, so runs that finish while the tuner runs are used
    :return: ``(one result per candidate tried, the chosen setting or None)``
    """
    from sb3_uduc.evaluation.paired import bootstrap_mean_ci

    if len(seeds) < 2:
        raise ValueError(f"the RL confirmation needs >= 2 seeds to know the seed noise, got {list(seeds)}")
    out = Path(out)
    models = out / "models"
    models.mkdir(parents=True, exist_ok=True)
    path = out / "rl_cells.jsonl"
    if train_cell is None:
        from functools import partial

        from sb3_uduc.evaluation.imported_runs import read_runs

        read_runs(import_runs)  # a missing file fails now, not after hours of cells
        train_cell = partial(_train_cell, runs=lambda: read_runs(import_runs)) if import_runs else _train_cell
    train = train_cell
    host = host_record()

    def run(setting: LossSetting, seed: int) -> None:
        row = train(setting, env_id, seed, timesteps, episodes, variant, models)
        row = {**row, **{k: v for k, v in host.items() if k != "versions"}, "timesteps": int(timesteps)}
        with path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
        if on_cell is not None:
            on_cell(row)

    results: list[RLResult] = []
    for setting in sorted(candidates, key=lambda s: -s.reg_coef):
        needed = [(s, seed) for seed in seeds for s in (setting.baseline, setting)]
        _run_cells(needed, path, out / "claims", run, poll_s)
        done = rl_cells(path)
        res = RLResult(setting.key)
        for seed in seeds:
            res.baseline_returns[seed] = float(done[(setting.baseline.key, seed)]["nominal_median"])
            res.returns[seed] = float(done[(setting.key, seed)]["nominal_median"])
        res.diffs = [res.returns[s] - res.baseline_returns[s] for s in seeds]
        res.interval = bootstrap_mean_ci(res.diffs, confidence=confidence)
        res.accepted = res.interval[1] >= 0.0
        results.append(res)
        if res.accepted:
            return results, setting
    return results, None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _claim(claims: Path, name: str) -> bool:
    """Take the cell ``name`` for this process (a file holding our pid); a dead process's claim is taken over."""
    claims.mkdir(parents=True, exist_ok=True)
    lock = claims / f"{name}.claim"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                owner = int(lock.read_text() or 0)
            except (OSError, ValueError):
                owner = 0
            if owner and (owner == os.getpid() or _alive(owner)):
                return owner == os.getpid()
            lock.unlink(missing_ok=True)  # stale: its process is gone
            continue
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        return True
    return False


def _run_cells(
    needed: Sequence[tuple[LossSetting, int]],
    path: Path,
    claims: Path,
    run: Callable[[LossSetting, int], None],
    poll_s: float,
) -> None:
    """Run every needed cell that no other process is running; wait for those that one is."""
    import time

    while True:
        done = rl_cells(path)
        todo = [(s, seed) for s, seed in needed if (s.key, seed) not in done]
        if not todo:
            return
        for setting, seed in todo:
            name = f"{setting.key.replace(':', '_')}-seed{seed}"
            if (setting.key, seed) not in rl_cells(path) and _claim(claims, name):
                try:
                    run(setting, seed)
                finally:
                    (claims / f"{name}.claim").unlink(missing_ok=True)
                break
        else:
            time.sleep(poll_s)  # the rest are running in other processes


def decision_record(
    loss: str, screened: Sequence[ScreenResult], results: Sequence[RLResult], chosen: LossSetting | None
) -> dict[str, Any]:
    """What the tuner decided, as a JSON-able dict (``tune-<loss>.json``).

    :param loss: the loss
    :param screened: the screen
    :param results: the RL confirmation
    :param chosen: the choice
    :return: the record
    """
    return {
        "loss": loss,
        "screen": [{**asdict(s), "verdict": s.verdict} for s in screened],
        "rl": [asdict(r) for r in results],
        "chosen": None if chosen is None else chosen.key,
        "chosen_reg_coef": None if chosen is None else chosen.reg_coef,
    }


def rl_markdown(path: str | Path) -> str:
    """The RL cells of ``rl_cells.jsonl`` as a Markdown table (one row per setting and seed).

    :param path: the file
    :return: the table
    """
    lines = [
        "| setting | seed | nominal median return | env steps | wall | CPU |",
        "|---|---:|---:|---:|---:|---|",
    ]
    cells = sorted(
        rl_cells(path).values(),
        key=lambda r: (LossSetting("nll").key != r["setting"], r["setting"], r["seed"]),
    )
    for r in cells:
        lines.append(
            f"| {r['setting']} | {r['seed']} | {r['nominal_median']:.0f} | {r['timesteps']} | "
            f"{float(r['wall_s']) / 60:.0f} min | {r.get('cpu', '')} |"
        )
    return "\n".join(lines) + "\n"
