"""The model-level check: fit ensembles with several losses on the SAME data, score them on perturbed sets.

:class:`LossSetting` names one loss configuration (``"uduc:0.1:tau=2"``) and builds its loss object
(:meth:`LossSetting.to_loss`); :class:`FitSettings` the ensemble and its training (by default those of the
task's CPU zoo entry); :func:`fit_ensemble` fits one; :func:`run_check` fits every setting for every seed on
the nominal training rows and scores it (:func:`~sb3_uduc.model_check.metrics.ensemble_metrics`) on the
nominal held-out rows and on each perturbed set, appending one JSON line per (setting, seed) to
``rows.jsonl`` so that a stopped check resumes.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from sb3_uduc.dynamics.ensemble import ProbabilisticEnsemble
from sb3_uduc.dynamics.losses import LOSS_NAMES, Loss
from sb3_uduc.dynamics.objective import build_loss, split_loss_options
from sb3_uduc.dynamics.trainer import EnsembleTrainer, NonFiniteLossError
from sb3_uduc.evaluation.host import host_record
from sb3_uduc.model_check.data import Transitions
from sb3_uduc.model_check.metrics import ensemble_metrics

__all__ = [
    "FitSettings",
    "LossSetting",
    "fit_ensemble",
    "host_record",
    "parse_setting",
    "read_rows",
    "run_check",
]

_OPTION_KEYS = {"tau": "uduc_tau", "reduction": "nll_reduction"}


@dataclass(frozen=True)
class LossSetting:
    """One loss configuration of the ensemble trainer, as the check's rows record it (:meth:`to_loss` builds it).

    :param loss: ``"nll"``, ``"l2"``, ``"fdiv"`` or ``"uduc"``
    :param reg_coef: the regularization coefficient ``lambda`` (0 for ``"nll"``)
    :param uduc_tau: UDUC's temperature ``tau`` (UDUC only)
    :param nll_reduction: reduction of the NLL over output dims, ``"mean"`` or ``"sum"``
    """

    loss: str
    reg_coef: float = 0.0
    uduc_tau: float = 1.0
    nll_reduction: str = "mean"

    def __post_init__(self) -> None:
        if self.loss not in LOSS_NAMES:
            raise ValueError(f"unknown loss {self.loss!r}; valid choices: {', '.join(LOSS_NAMES)}")
        if self.loss != "uduc" and self.uduc_tau != 1.0:
            raise ValueError(f"tau is a UDUC setting; {self.loss!r} takes none")
        self.to_loss()  # the loss object checks the rest

    def to_loss(self, **options: Any) -> Loss:
        """The loss object of this setting (:func:`~sb3_uduc.dynamics.objective.build_loss`).

        :param options: further flat loss options (``fdiv_squash``, ...; from :attr:`FitSettings.trainer_kwargs`)
        :return: e.g. ``UDUC(coef=0.1, tau=2.0)``
        :raises ValueError: for an invalid setting, naming it
        """
        flat: dict[str, Any] = {"nll_reduction": self.nll_reduction, **options}
        if self.loss == "uduc":
            flat["uduc_tau"] = self.uduc_tau
        return build_loss(self.loss, reg_coef=self.reg_coef, **flat)

    @property
    def key(self) -> str:
        """The canonical spelling, e.g. ``"uduc:0.1:tau=2"`` (what :func:`parse_setting` reads back)."""
        parts = [self.loss] if self.loss == "nll" else [self.loss, f"{self.reg_coef:g}"]
        if self.uduc_tau != 1.0:
            parts.append(f"tau={self.uduc_tau:g}")
        if self.nll_reduction != "mean":
            parts.append(f"reduction={self.nll_reduction}")
        return ":".join(parts)

    @property
    def baseline(self) -> LossSetting:
        """The unregularized setting with the same NLL reduction (what this one is compared with)."""
        return LossSetting("nll", nll_reduction=self.nll_reduction)

    def trainer_kwargs(self) -> dict[str, Any]:
        """:return: the keyword arguments of :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer` (the loss object)"""
        return {"loss": self.to_loss()}


def parse_setting(text: str) -> LossSetting:
    """``"nll"``, ``"uduc:0.01"``, ``"uduc:1:tau=2"``, ``"l2:1e-4:reduction=sum"`` -> :class:`LossSetting`.

    :param text: ``LOSS[:COEF][:tau=T][:reduction=mean|sum]``
    :return: the setting
    :raises ValueError: naming the valid form and choices
    """
    form = (
        "LOSS[:COEF][:tau=T][:reduction=mean|sum], e.g. nll, uduc:0.01, uduc:1:tau=2, l2:1e-4:reduction=sum"
    )
    head, *rest = str(text).strip().split(":")
    kwargs: dict[str, Any] = {"loss": head}
    if head not in LOSS_NAMES:
        raise ValueError(
            f"setting {text!r}: unknown loss {head!r}; valid losses: {', '.join(LOSS_NAMES)} ({form})"
        )
    for part in rest:
        name, eq, value = part.partition("=")
        try:
            if not eq:
                if "reg_coef" in kwargs:
                    raise ValueError("two coefficients")
                kwargs["reg_coef"] = float(part)
            elif name in _OPTION_KEYS:
                kwargs[_OPTION_KEYS[name]] = value if name == "reduction" else float(value)
            else:
                raise ValueError(f"unknown option {name!r} (valid: {', '.join(_OPTION_KEYS)})")
        except ValueError as exc:
            raise ValueError(f"setting {text!r}: {exc} ({form})") from None
    if head != "nll" and "reg_coef" not in kwargs:
        raise ValueError(f"setting {text!r}: {head!r} needs a coefficient ({form})")
    try:
        return LossSetting(**kwargs)
    except ValueError as exc:
        raise ValueError(f"setting {text!r}: {exc}") from None


@dataclass(frozen=True)
class FitSettings:
    """The ensemble and how long it trains (every setting of a check gets the same).

    Training mimics the model-based learner: ``rounds`` warm-started rounds of at most ``steps_per_round``
    gradient steps (holdout early stopping within a round), on the nominal training rows.

    :param ensemble_size: members ``B``
    :param hidden: hidden layer widths
    :param lr: Adam learning rate
    :param batch_size: rows per member per gradient step
    :param rounds: training rounds
    :param steps_per_round: gradient-step cap per round
    :param trainer_kwargs: further :class:`~sb3_uduc.dynamics.trainer.EnsembleTrainer` arguments (flat loss
        options such as ``fdiv_squash`` go into every setting's loss object)
    """

    ensemble_size: int = 5
    hidden: tuple[int, ...] = (200, 200, 200, 200)
    lr: float = 1e-3
    batch_size: int = 256
    rounds: int = 15
    steps_per_round: int = 200
    trainer_kwargs: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_zoo(cls, env_id: str, variant: str = "cpu", **overrides: Any) -> FitSettings:
        """The ensemble settings of a zoo entry (``SACWithModel``'s config for ``env_id``).

        :param env_id: the task ID
        :param variant: the zoo variant (``"cpu"``: the CPU entry; its ``model_max_steps`` is a round's cap)
        :param overrides: fields to set instead
        :return: the settings
        """
        from sb3_uduc.config import load_zoo_config

        entry = load_zoo_config(env_id, conf=None, variant=variant)
        values: dict[str, Any] = {
            "ensemble_size": int(entry.get("ensemble_size", cls.ensemble_size)),
            "hidden": tuple(int(h) for h in entry.get("model_hidden", cls.hidden)),
            "lr": float(entry.get("model_lr", cls.lr)),
            "batch_size": int(entry.get("model_batch_size", cls.batch_size)),
        }
        if entry.get("model_max_steps"):
            values["steps_per_round"] = int(entry["model_max_steps"])
        values.update(overrides)
        return cls(**values)


def fit_ensemble(
    setting: LossSetting, data: Transitions, fit: FitSettings, seed: int
) -> tuple[ProbabilisticEnsemble, dict[str, float]]:
    """Fit one ensemble on ``data`` (fresh weights from ``seed``).

    :param setting: the loss
    :param data: nominal training rows
    :param fit: ensemble and training settings
    :param seed: seed of the initial weights and of the trainer
    :return: ``(ensemble, the last round's metrics)``
    :raises NonFiniteLossError: when the loss or a gradient becomes non-finite
    """
    torch.manual_seed(int(seed))
    ens = ProbabilisticEnsemble(
        data.obs.shape[1],
        data.actions.shape[1],
        ensemble_size=fit.ensemble_size,
        hidden_sizes=fit.hidden,
        device="cpu",
    )
    loss_options, other = split_loss_options(fit.trainer_kwargs)
    trainer = EnsembleTrainer(
        ens,
        loss=setting.to_loss(**loss_options),
        lr=fit.lr,
        batch_size=fit.batch_size,
        max_steps=fit.steps_per_round,
        seed=int(seed),
        **other,
    )
    info: dict[str, float] = {}
    for _ in range(fit.rounds):
        info = trainer.fit(*data.arrays())
    info["gradient_steps"] = float(trainer.num_updates)
    return ens, info


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a check's ``rows.jsonl`` (empty when there is none yet).

    :param path: the file
    :return: one dict per (setting, seed)
    """
    path = Path(path)
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def run_check(
    settings: Sequence[LossSetting],
    train: Transitions,
    sets: Mapping[str, Transitions],
    fit: FitSettings,
    seeds: Iterable[int],
    rows_path: str | Path,
    set_params: Mapping[str, tuple[str, float]] | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Fit every setting for every seed (those not yet in ``rows_path``) and score it on every set.

    :param settings: the loss settings
    :param train: the nominal training rows (the same for every fit)
    :param sets: set name -> rows to score (``"nominal"``: held-out nominal rows; perturbed sets)
    :param fit: ensemble and training settings
    :param seeds: fit seeds (every setting gets every seed)
    :param rows_path: ``rows.jsonl`` to append to (and to resume from)
    :param set_params: set name -> ``(parameter, value)`` of the perturbed sets, recorded in the rows
    :param on_row: called with each new row (progress)
    :return: every row of ``rows_path`` (old and new)

    Two processes may share ``rows_path`` (each appends whole lines): a fit another process has finished is
    skipped, one it is still running is not known and is fitted again (the later row counts).
    """
    rows_path = Path(rows_path)
    done = {(r["setting"], int(r["seed"])) for r in read_rows(rows_path)}
    host = host_record()
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    for setting in settings:
        for seed in seeds:
            done |= {(r["setting"], int(r["seed"])) for r in read_rows(rows_path)}  # another process's rows
            if (setting.key, int(seed)) in done:
                continue
            t0 = time.perf_counter()
            row: dict[str, Any] = {"setting": setting.key, **asdict(setting), "seed": int(seed)}
            try:
                ens, info = fit_ensemble(setting, train, fit, int(seed))
            except NonFiniteLossError as exc:
                row.update(failed=str(exc))
            else:
                row["fit"] = {
                    k: info[k] for k in ("holdout_mse", "regularizer", "gradient_steps") if k in info
                }
                row["sets"] = {
                    name: {**ensemble_metrics(ens, data), **_param_fields(name, set_params)}
                    for name, data in sets.items()
                }
            row.update(fit_s=round(time.perf_counter() - t0, 2), fit_settings=_jsonable(asdict(fit)), **host)
            with rows_path.open("a", encoding="utf-8") as f:
                f.write(json.dumps(row) + "\n")
                f.flush()
                os.fsync(f.fileno())
            done.add((setting.key, int(seed)))
            if on_row is not None:
                on_row(row)
    return read_rows(rows_path)


def _param_fields(name: str, set_params: Mapping[str, tuple[str, float]] | None) -> dict[str, Any]:
    if set_params is None or name not in set_params:
        return {}
    param, value = set_params[name]
    return {"param": param, "value": float(value)}


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=list))
