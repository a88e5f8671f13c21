"""Run folders of ``train``: a new run (:func:`setup_run`), the rolling checkpoint (:class:`RunCheckpoint`) and
``--resume`` (:func:`resume_run`).

A resumed run's logs read like one uninterrupted run: the checkpoint records, beside the model, how many episodes
``monitor.csv`` held, the monitor's clock and the run's wall time so far (``checkpoint.json``); ``--resume``
drops the rows of ``monitor.csv`` and ``progress.csv`` written after the checkpoint (the work that was lost),
continues both files, the monitor's ``t`` column and the wall time from there (:class:`ContinuedCSVOutputFormat`).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import CSVOutputFormat

from sb3_uduc.train.arguments import CLI_OWNED, parse_hyperparams
from sb3_uduc.train.settings import build_train_env, learner_of_algo, randomize_ranges, resolve_hyperparams

__all__ = [
    "CHECKPOINT_BUFFER",
    "CHECKPOINT_STATE",
    "CHECKPOINT_ZIP",
    "ContinuedCSVOutputFormat",
    "RunCheckpoint",
    "new_run_dir",
    "resume_run",
    "setup_run",
    "trim_monitor_csv",
    "trim_progress_csv",
]

#: File names of the rolling checkpoint inside a run folder.
CHECKPOINT_ZIP = "checkpoint.zip"
CHECKPOINT_BUFFER = "checkpoint_replay_buffer.pkl"
#: The checkpoint's step, episodes in ``monitor.csv``, monitor clock and wall time (what ``--resume`` continues).
CHECKPOINT_STATE = "checkpoint.json"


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
    killed while saving keeps its previous checkpoint. :meth:`save` also writes ``checkpoint.json``: the step,
    the episodes in ``monitor.csv``, the monitor's clock and the wall time since the run started (all parts).

    :param run_dir: the run folder
    :param save_freq: env steps between checkpoints (0: none; :meth:`save` still works, e.g. on Ctrl-C)
    :param started: ``time.perf_counter()`` reading at which the run (its first part) started
    :param episodes_before: episodes in ``monitor.csv`` before this part's monitor was opened (``--resume``)
    """

    def __init__(
        self, run_dir: Path, save_freq: int, started: float | None = None, episodes_before: int = 0
    ) -> None:
        super().__init__(verbose=0)
        self.run_dir = Path(run_dir)
        self.save_freq = int(save_freq)
        self.started = time.perf_counter() if started is None else float(started)
        self.episodes_before = int(episodes_before)

    def _on_step(self) -> bool:
        if self.save_freq > 0 and self.num_timesteps % self.save_freq == 0:
            self.save()
        return True

    def save(self, model: Any = None) -> None:
        """Write the checkpoint now.

        :param model: the model to save (default: the callback's, once training started)
        """
        from sb3_uduc.sac_with_model import synthetic_buffer_path

        model = self.model if model is None else model
        state: dict[str, Any] = {
            "num_timesteps": int(model.num_timesteps),
            "wall_time_s": time.perf_counter() - self.started,
        }
        monitor = _monitor_of(model)
        if monitor is not None:
            state["monitor_episodes"] = self.episodes_before + len(monitor.get_episode_lengths())
            state["monitor_time_s"] = time.time() - monitor.t_start
        tmp_zip = self.run_dir / f".tmp_{CHECKPOINT_ZIP}"
        tmp_buf = self.run_dir / f".tmp_{CHECKPOINT_BUFFER}"
        tmp_state = self.run_dir / f".tmp_{CHECKPOINT_STATE}"
        model.save(tmp_zip)
        model.save_replay_buffer(tmp_buf)
        tmp_state.write_text(json.dumps(state))
        pairs = [(tmp_zip, self.run_dir / CHECKPOINT_ZIP), (tmp_buf, self.run_dir / CHECKPOINT_BUFFER)]
        if synthetic_buffer_path(tmp_buf).exists():
            pairs.append(
                (synthetic_buffer_path(tmp_buf), synthetic_buffer_path(self.run_dir / CHECKPOINT_BUFFER))
            )
        pairs.append((tmp_state, self.run_dir / CHECKPOINT_STATE))
        for tmp, final in pairs:
            os.replace(tmp, final)


def _monitor_of(model: Any) -> Any:
    """The training env's :class:`~stable_baselines3.common.monitor.Monitor` (``None`` without one)."""
    from stable_baselines3.common.monitor import Monitor

    env = model.get_env()
    inner = getattr(env, "envs", [None])[0]
    while inner is not None and not isinstance(inner, Monitor):
        inner = getattr(inner, "env", None)
    return inner


def _replace_lines(path: Path, lines: list[str]) -> None:
    tmp = path.with_name(f".tmp_{path.name}")
    tmp.write_text("".join(lines))
    os.replace(tmp, path)


def trim_monitor_csv(path: Path, episodes: int | None, num_timesteps: int) -> int:
    """Drop the episodes of ``monitor.csv`` logged after a checkpoint (in place, atomically).

    :param path: the ``monitor.csv`` (a missing file is left missing)
    :param episodes: episodes the file held at the checkpoint (``None``, from an older checkpoint: as many
        episodes as fit into ``num_timesteps`` env steps)
    :param num_timesteps: the checkpoint's step
    :return: the episodes kept
    """
    if not path.is_file():
        return 0
    lines = path.read_text().splitlines(keepends=True)
    head = 2 if lines and lines[0].startswith("#") else 1  # SB3's '#{json}' line, then 'r,l,t'
    rows = lines[head:]
    if episodes is None:
        column = next(csv.reader([lines[head - 1]])).index("l") if len(lines) >= head else 1
        total, episodes = 0, 0
        for row in csv.reader(rows):
            total += int(float(row[column]))
            if total > num_timesteps:
                break
            episodes += 1
    episodes = min(int(episodes), len(rows))
    _replace_lines(path, lines[: head + episodes])
    return episodes


def trim_progress_csv(path: Path, num_timesteps: int) -> None:
    """Drop the rows of SB3's ``progress.csv`` logged after a checkpoint (``time/total_timesteps`` beyond it).

    :param path: the ``progress.csv`` (a missing file is left missing)
    :param num_timesteps: the checkpoint's step
    """
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    if not lines:
        return
    keys = next(csv.reader([lines[0]]))
    if "time/total_timesteps" not in keys:
        return
    column = keys.index("time/total_timesteps")
    kept = [lines[0]]
    for line, row in zip(lines[1:], csv.reader(lines[1:]), strict=True):
        step = row[column] if column < len(row) else ""
        if step and float(step) > num_timesteps:
            break
        kept.append(line)
    _replace_lines(path, kept)


class ContinuedCSVOutputFormat(CSVOutputFormat):
    """SB3's csv log format that continues an existing file (its header and rows) instead of truncating it.

    :param filename: the csv file (a missing or empty one is started as SB3 does)
    """

    def __init__(self, filename: str) -> None:
        path = Path(filename)
        if not path.is_file() or path.stat().st_size == 0:
            super().__init__(filename)
            return
        self.file = open(filename, "r+")  # noqa: SIM115 - closed by close(), as SB3's
        header = self.file.readline()
        self.keys = next(csv.reader([header])) if header.strip() else []
        self.separator = ","
        self.quotechar = '"'
        self.file.seek(0, os.SEEK_END)


def resume_run(args: argparse.Namespace) -> tuple[Any, int, Path]:
    """Load the checkpoint of ``args.resume`` (model, replay buffer, synthetic buffer) and its config.

    ``monitor.csv`` and ``progress.csv`` lose the rows written after the checkpoint and are continued from
    there (see the module docstring).

    :param args: parsed :func:`~sb3_uduc.train.arguments.build_parser` arguments; the run's ``config.yml`` sets
        ``env``, ``algo``, ``seed``, ``variant`` and ``dr_ranges``; sets ``args.resume_state`` (the earlier
        parts' ``wall_time_s`` and the ``monitor_episodes`` kept)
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
    learner, model_based = learner_of_algo(args.algo)
    cls: Any = learner.model_based_class() if model_based else learner.model_free_class()
    model = cls.load(run_dir / CHECKPOINT_ZIP, env=None, device=resolve_device(args.device, "--device"))
    step = int(model.num_timesteps)
    state_path = run_dir / CHECKPOINT_STATE
    state = json.loads(state_path.read_text()) if state_path.is_file() else {}
    if state.get("num_timesteps") != step:  # not this checkpoint's (killed between its files): only the step
        state = {"num_timesteps": step}
    # the logs continue from the checkpoint, as if the run had never stopped: the lost work's rows go
    episodes = trim_monitor_csv(run_dir / "monitor.csv", state.get("monitor_episodes"), step)
    trim_progress_csv(run_dir / "progress.csv", step)
    env = Monitor(
        build_train_env(args.env, args.dr_ranges), str(run_dir / "monitor.csv"), override_existing=False
    )
    env.t_start -= float(state.get("monitor_time_s", 0.0))  # its 't' column continues the first part's clock
    model.set_env(env)
    model.load_replay_buffer(run_dir / CHECKPOINT_BUFFER)
    #: what the driver continues: the wall time of the earlier parts and the episodes already logged
    args.resume_state = {"wall_time_s": float(state.get("wall_time_s", 0.0)), "monitor_episodes": episodes}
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
