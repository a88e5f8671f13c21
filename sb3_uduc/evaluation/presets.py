"""The named sweep configurations of ``--config`` (:data:`PRESETS`) and the loading of a preset or YAML file.

A preset is a mapping of :class:`~sb3_uduc.evaluation.sweep_config.SweepConfig` fields;
:func:`sb3_uduc.evaluation.sweep_config.make_config` starts from one (:func:`load_preset`) and applies the
explicit settings. A ``.yml`` file of such fields (optionally ``base: <preset>``, default ``default``) works
as a preset too: its fields replace the base preset's, its ``hyperparams`` are merged into the base's.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["PRESETS", "PRESET_ESTIMATES", "UnknownPresetError", "hyperparams_of", "load_preset"]


class UnknownPresetError(KeyError):
    """A ``--config`` name that is neither a preset nor a YAML file (the message lists the presets)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


#: ``--config`` presets (times are estimates from the training runs' speed, see :data:`PRESET_ESTIMATES`):
#:
#: * ``default`` -- ``make eval``: walker_stand, MBPO, MBPO+UDUC and SAC (1 update/step), 1 seed, the CPU zoo
#:   entry (``UDUC/WalkerStand-v0@cpu``, 2e4 steps), all four parameters x 10 values x 10 episodes;
#: * ``study`` -- the CPU reproduction of the paper's Fig. 5: nll l2 fdiv uduc sac, 3 seeds, the same entry and
#:   grid, nominal threshold 600, the 10%-quantile Robust-AUC as the alternative reading;
#: * ``study-v2`` / ``study-v2-walk`` -- the paper's question at matched nominal skill (RESULTS.md, pre-registered):
#:   walker_stand nll l2 fdiv uduc sac / walker_walk nll uduc sac, 5 seeds, Table 1's 20 values, 10 episodes,
#:   the CPU entry (its tuned coefficients), nominal thresholds 600 / 500, the 10%-quantile reading;
#: * ``paper`` -- the paper's protocol (Table 1 grid of 20 values, 100 episodes, 5 seeds, Table 4
#:   hyperparameters, 2e5 steps): for a GPU or a cluster;
#: * ``dr`` -- domain randomization beside the single-environment learners: sac sac-dr nll nll-dr uduc
#:   uduc-dr on walker_stand, 3 seeds, the study's entry, grid, episodes and report settings, the ``narrow``
#:   DR range (``--dr-ranges wide`` for Table 1's whole test range);
#: * ``tiny`` -- a seconds-long smoke test on the cart-pole (``--quick``).
PRESETS: dict[str, dict[str, Any]] = {
    "default": {
        "task": "walker_stand",
        "algos": ("nll", "uduc", "sac"),
        "seeds": (0,),
        "episodes": 10,
        "grid_points": 10,
        "zoo_variant": "cpu",
        "train_eval_freq": 2000,
        "train_eval_episodes": 5,
    },
    "paper": {
        "task": "walker_stand",
        "algos": ("nll", "l2", "fdiv", "uduc"),
        "seeds": (0, 1, 2, 3, 4),
        "episodes": 100,
        "grid_points": 20,
        "zoo_variant": "paper",
        "train_eval_freq": 10000,
        "train_eval_episodes": 10,
    },
    "tiny": {
        "task": "cartpole_balance",
        "algos": ("sac",),
        "seeds": (0, 1),
        "episodes": 2,
        "grid_points": 2,
        "timesteps": 200,
        "nominal_episodes": 2,
        "train_eval_freq": 100,
        "train_eval_episodes": 1,
        "hyperparams": {"learning_starts": 50, "batch_size": 32, "policy_kwargs": {"net_arch": [16, 16]}},
    },
    "study": {
        "task": "walker_stand",
        "algos": ("nll", "l2", "fdiv", "uduc", "sac"),
        "seeds": (0, 1, 2),
        "episodes": 10,
        "grid_points": 10,
        "zoo_variant": "cpu",
        "train_eval_freq": 2000,
        "train_eval_episodes": 5,
        "nominal_threshold": 600.0,
        "alt_quantile": 0.1,
    },
    "study-v2": {
        "task": "walker_stand",
        "algos": ("nll", "l2", "fdiv", "uduc", "sac"),
        "seeds": (0, 1, 2, 3, 4),
        "episodes": 10,
        "grid_points": 20,
        "zoo_variant": "cpu",
        "train_eval_freq": 2000,
        "train_eval_episodes": 10,
        "nominal_threshold": 600.0,
        "alt_quantile": 0.1,
    },
    "dr": {
        "task": "walker_stand",
        "algos": ("sac", "sac-dr", "nll", "nll-dr", "uduc", "uduc-dr"),
        "seeds": (0, 1, 2),
        "episodes": 10,
        "grid_points": 10,
        "zoo_variant": "cpu",
        "train_eval_freq": 2000,
        "train_eval_episodes": 5,
        "nominal_threshold": 600.0,
        "alt_quantile": 0.1,
        "dr_ranges": "narrow",
    },
}

PRESETS["study-v2-walk"] = {
    **PRESETS["study-v2"],
    "task": "walker_walk",
    "algos": ("nll", "uduc", "sac"),
    "nominal_threshold": 500.0,
}

#: Wall time of the walker presets on 2 cores with 2 workers, estimated from their cells' measured times (no
#: preset has been timed as one command; the ``--help`` text shows these). The host decides: the cell times
#: and hosts behind them are in docs/sweep.md, "Presets"; compare ``benchmarks/sac_update.py`` with
#: BENCHMARKS.md before a long run.
PRESET_ESTIMATES: dict[str, str] = {
    "default": (
        "about 50 min on 2 idle cores of a host like the 2026-12-15 one, about 2.5 h where GEMM is 4x slower "
        "(estimate from its cells' measured times in the study: the nll and uduc training cells in parallel, "
        "72 and 51 min beside other jobs on 12-15, 130-156 min on 12-21/22, then SAC 7-13 min and 120 "
        "evaluation cells of 8-21 s on 2 workers)"
    ),
    "study": (
        "about 5 h on 2 idle cores of a host like the 2026-12-15 one, about 16 h where GEMM is 4x slower "
        "(estimate from the measured cells: 12 SACWithModel cells of ~40 min of one core, 2.2-2.6 h on the "
        "slow host, 3 SAC cells of 7-13 min, 600 evaluation cells of 8-21 s; resumable across sessions)"
    ),
    "study-v2": (
        "about 6-13 h on 2 idle cores (from the study's measured cells on the two 2026-12-24 hosts: 20 "
        "SACWithModel cells of 30-69 min of one core, 5 SAC cells of ~6 min, 2000 evaluation cells of 3.5-6 s); "
        "resumable across sessions"
    ),
    "study-v2-walk": (
        "about 4-7 h on 2 idle cores (from the measured cells on the two 2026-12-24 hosts: 10 SACWithModel cells "
        "of 38-70 min of one core, 5 SAC cells of ~7 min, 1200 evaluation cells of 3.5-6 s); resumable across "
        "sessions"
    ),
    "dr": (
        "about 5 h on 2 idle cores of a host like the 2026-12-15 one, about 16 h where GEMM is 4x slower "
        "(estimate: 12 SACWithModel cells and 6 SAC cells as in the study -- the DR resets add ~20 x 2 ms per "
        "run --, 720 evaluation cells); about half when the sac/nll/uduc cells of a finished study are copied "
        "into the folder first: they are reused"
    ),
}


def hyperparams_of(values: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The ``hyperparams`` mapping of a preset / config file / override, checked and converted.

    :param values: sweep settings, with or without a ``hyperparams`` key
    :param where: what they come from (for the error messages)
    :return: the checked hyperparameters (empty without the key)
    :raises ValueError: when ``hyperparams`` is not a mapping or a value is invalid
        (:class:`~sb3_uduc.hyperparams.HyperparameterError`)
    """
    from sb3_uduc.hyperparams import validate_hyperparams

    raw = values.get("hyperparams") or {}
    if not isinstance(raw, Mapping):
        raise ValueError(f"{where}: hyperparams must be a mapping of hyperparameters, got {raw!r}")
    return validate_hyperparams(raw, where=where)


def load_preset(name: str) -> dict[str, Any]:
    """The settings of a preset, or of a YAML file of sweep settings on top of its base preset.

    :param name: a :data:`PRESETS` name or the path of a ``.yml`` / ``.yaml`` file
    :return: a fresh dict of :class:`~sb3_uduc.evaluation.sweep_config.SweepConfig` fields (not yet checked)
    :raises UnknownPresetError: for a name that is neither a preset nor a YAML file, or an unknown ``base``
    :raises ValueError: for a file that is not a mapping
    """
    if name in PRESETS:
        return dict(PRESETS[name])
    path = Path(name)
    if path.suffix in (".yml", ".yaml") and path.is_file():
        import yaml

        data = yaml.safe_load(path.read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a sweep config must be a mapping of SweepConfig fields")
        base_name = data.pop("base", "default")
        if base_name not in PRESETS:
            raise UnknownPresetError(
                f"{path}: unknown base preset {base_name!r}; valid presets: {', '.join(PRESETS)}"
            )
        base = dict(PRESETS[base_name])
        if "hyperparams" in data:  # merged into the base preset's, like explicit overrides
            data["hyperparams"] = {
                **base.get("hyperparams", {}),
                **hyperparams_of(data, f"sweep config {path}"),
            }
        base.update(data)
        return base
    raise UnknownPresetError(
        f"unknown sweep config {name!r}; valid configs: {', '.join(PRESETS)} (or a path to a .yml file)"
    )
