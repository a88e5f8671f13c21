"""Run folders of ``train``: a new run (:func:`setup_run`), the rolling checkpoint (:class:`RunCheckpoint`) and
``--resume`` (:func:`resume_run`)."""

from __future__ import annotations

import argparse
import json
import re
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback

from sb3_uduc.train.arguments import CLI_OWNED, parse_hyperparams
from sb3_uduc.train.settings import build_train_env, learner_of_algo, randomize_ranges, resolve_hyperparams

__all__ = ["CHECKPOINT_BUFFER", "CHECKPOINT_ZIP", "RunCheckpoint", "new_run_dir", "resume_run", "setup_run"]

#: File names of the rolling checkpoint inside a run folder.
CHECKPOINT_ZIP = "checkpoint.zip"
CHECKPOINT_BUFFER = "checkpoint_replay_buffer.pkl"


def _slug(env_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", env_id).strip("_")


def setup_run(args: argparse.Namespace) -> tuple[Any, int, Path]:
    """A new run: resolve the hyperparameters, create the run folder with its ``config.yml`` and build the env and
    the model (all configuration errors happen here).

    :param args: parsed :func:`~sb3_uduc.train.arguments.build_parser` arguments (sets ``args.dr_ranges``)
    :return: ``(model, n_timesteps, run folder)``
    """
    from stable_baselines3.common.monitor import Monitor

    from sb3_uduc.devices import resolve_device
    from sb3_uduc.hyperparams.schema import validate_hyperparams
    from sb3_uduc.learners import make_model_free

    overrides = parse_hyperparams(args.hyperparams)
    owned = [f"{k!r} (use {CLI_OWNED[k]})" for k in overrides if k in CLI_OWNED]
    if owned:
        raise ValueError(f"--hyperparams must not set {', '.join(owned)}")
    overrides = validate_hyperparams(overrides, where="--hyperparams")
    if args.model_loss is not None:
        overrides["model_loss"] = args.model_loss
    kwargs, n_timesteps = resolve_hyperparams(args.env, args.conf, args.variant, args.algo, overrides)
    if args.n_timesteps is not None:
        n_timesteps = int(args.n_timesteps)
    if n_timesteps is None:
        raise ValueError(f"no n_timesteps for {args.env!r} in the zoo entry: pass -n/--n-timesteps")
    args.dr_ranges = randomize_ranges(args.env, args.randomize)
    dr = {"randomize": args.dr_ranges} if args.dr_ranges else {}
    device = str(resolve_device(args.device, "--device"))  # warns when "cuda" falls back to the CPU
    name = f"{_slug(args.env)}{'-dr' if dr else ''}_{args.seed}"
    run_dir = new_run_dir(Path(args.log_folder) / args.algo, name)
    (run_dir / "config.yml").write_text(
        yaml.safe_dump(
            {
                "env": args.env,
                "algo": args.algo,
                "n_timesteps": n_timesteps,
                "seed": args.seed,
                "variant": args.variant,
                "device": device,
                **dr,
                **_plain(kwargs),
            },
            sort_keys=False,
        )
    )
    try:
        env = Monitor(build_train_env(args.env, args.dr_ranges), str(run_dir / "monitor.csv"))
        policy = kwargs.pop("policy")
        learner, model_based = learner_of_algo(args.algo)
        common = {"seed": args.seed, "device": device, "verbose": args.verbose}
        if model_based:
            model: Any = learner.model_based_class()(policy, env, zoo_variant=None, **common, **kwargs)
        else:
            model = make_model_free(learner.name, policy, env, **common, **kwargs)
    except BaseException:  # a configuration error leaves no run folder behind (it was created just above)
        shutil.rmtree(run_dir, ignore_errors=True)
        raise
    return model, n_timesteps, run_dir


def new_run_dir(parent: Path, name: str) -> Path:
    """Create and return ``parent/name``, or ``parent/name_<k>`` (k = 2, 3, ...) when that already holds files.

    :param parent: folder of the runs (``<log-folder>/<algo>``)
    :param name: ``<env>_<seed>``
    :return: the new, empty run folder
    """
    candidate, k = parent / name, 1
    while candidate.exists() and any(candidate.iterdir()):
        k += 1
        candidate = parent / f"{name}_{k}"
    candidate.mkdir(parents=True, exist_ok=True)
    return candidate


class RunCheckpoint(BaseCallback):
    """Every ``save_freq`` env steps: the model, its replay buffer (and a model-based learner's synthetic buffer) as ONE
    rolling checkpoint in the run folder, each file written to a temporary name and then renamed, so a run
    killed while saving keeps its previous checkpoint.

    :param run_dir: the run folder
    :param save_freq: env steps between checkpoints
    """

    def __init__(self, run_dir: Path, save_freq: int) -> None:
        super().__init__(verbose=0)
        self.run_dir = Path(run_dir)
        self.save_freq = int(save_freq)

    def _on_step(self) -> bool:
        if self.num_timesteps % self.save_freq == 0:
            self.save()
        return True

    def save(self) -> None:
        """Write the checkpoint now."""
        import os

        from sb3_uduc.sac_with_model import synthetic_buffer_path

        tmp_zip = self.run_dir / f".tmp_{CHECKPOINT_ZIP}"
        tmp_buf = self.run_dir / f".tmp_{CHECKPOINT_BUFFER}"
        self.model.save(tmp_zip)
        model: Any = self.model
        model.save_replay_buffer(tmp_buf)
        pairs = [(tmp_zip, self.run_dir / CHECKPOINT_ZIP), (tmp_buf, self.run_dir / CHECKPOINT_BUFFER)]
        if synthetic_buffer_path(tmp_buf).exists():
            pairs.append(
                (synthetic_buffer_path(tmp_buf), synthetic_buffer_path(self.run_dir / CHECKPOINT_BUFFER))
            )
        for tmp, final in pairs:
            os.replace(tmp, final)
        (self.run_dir / "checkpoint.json").write_text(json.dumps({"num_timesteps": int(self.num_timesteps)}))


def resume_run(args: argparse.Namespace) -> tuple[Any, int, Path]:
    """Load the checkpoint of ``args.resume`` (model, replay buffer, synthetic buffer) and its config.

    :param args: parsed :func:`~sb3_uduc.train.arguments.build_parser` arguments; the run's ``config.yml`` sets
        ``env``, ``algo``, ``seed``, ``variant`` and ``dr_ranges``
    :return: ``(model, n_timesteps, run folder)``
    """
    from stable_baselines3.common.monitor import Monitor

    from sb3_uduc.devices import resolve_device

    run_dir = Path(args.resume)
    config_path = run_dir / "config.yml"
    if not config_path.is_file():
        raise FileNotFoundError(f"--resume {args.resume}: no config.yml there (not a run folder of this CLI)")
    config = yaml.safe_load(config_path.read_text())
    if (run_dir / "results.json").is_file():
        raise ValueError(f"--resume {args.resume}: that run has finished (results.json exists)")
    if not (run_dir / CHECKPOINT_ZIP).is_file():
        raise FileNotFoundError(
            f"--resume {args.resume}: no {CHECKPOINT_ZIP} (the run was stopped before its first checkpoint, "
            "see --save-freq); start it again instead"
        )
    for option, key in (("--env", "env"), ("--algo", "algo")):
        given = getattr(args, key)
        if given is not None and key == "env" and given != config[key]:
            raise ValueError(f"--resume {args.resume}: {option} {given} contradicts the run's {config[key]}")
    args.env, args.algo = config["env"], config["algo"]
    args.seed = int(config.get("seed", args.seed))
    args.variant = config.get("variant", args.variant)
    n_timesteps = int(config["n_timesteps"])
    args.dr_ranges = config.get("randomize") or None  # the run's own DR ranges
    given = randomize_ranges(args.env, getattr(args, "randomize", None))
    if given is not None and given != args.dr_ranges:
        raise ValueError(
            f"--resume {args.resume}: --randomize {' '.join(args.randomize)} contradicts the run's "
            f"{'ranges ' + json.dumps(args.dr_ranges) if args.dr_ranges else 'nominal training (no --randomize)'}"
            " (drop --randomize: the run's config.yml fixes it)"
        )
    env = Monitor(
        build_train_env(args.env, args.dr_ranges), str(run_dir / "monitor.csv"), override_existing=False
    )
    learner, model_based = learner_of_algo(args.algo)
    cls: Any = learner.model_based_class() if model_based else learner.model_free_class()
    model = cls.load(run_dir / CHECKPOINT_ZIP, env=env, device=resolve_device(args.device, "--device"))
    model.load_replay_buffer(run_dir / CHECKPOINT_BUFFER)
    progress = run_dir / "progress.csv"
    if progress.exists():  # SB3's csv logger truncates: keep the rows logged before the interruption
        progress.rename(run_dir / f"progress_until_{int(model.num_timesteps)}.csv")
    return model, n_timesteps, run_dir


def _plain(value: Any) -> Any:
    """Make kwargs YAML-safe (tuples -> lists, classes -> dotted names)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)
