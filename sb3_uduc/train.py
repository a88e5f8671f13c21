"""``python -m sb3_uduc train``: train a model-based learner (or its model-free algorithm) from a zoo config.

Example (the CPU-sized walker entry, MBPO + UDUC)::

    python -m sb3_uduc train --env UDUC/WalkerStand-v0 --conf zoo_configs/sac_with_model.yml --variant cpu

``--algo`` names the learner, one scheme for all (:mod:`sb3_uduc.learners`): ``sac_with_model`` (the default),
``td3_with_model``, ``tqc_with_model`` and ``crossq_with_model`` are the model-based learners (MBPO,
``--model-loss nll|l2|fdiv|uduc``); ``sac``, ``td3``, ``tqc`` and ``crossq`` are the model-free algorithms of
SB3 / sb3-contrib with the same entry's settings, model options dropped (TD3's ``exploration_noise`` becomes
SB3's ``action_noise``). Each learner reads its own bundled file ``zoo_configs/<learner>_with_model.yml``
unless ``--conf`` is given; ``tqc*`` and ``crossq*`` need the ``[contrib]`` extra.

Writes into ``<log-folder>/<algo>/<env>_<seed>/``: ``model.zip``, ``config.yml`` (the resolved
hyperparameters), ``monitor.csv`` (training episodes), ``progress.csv`` (SB3 logger: ``model/*``, ``train/*``,
``rollout/*``), tensorboard event files when tensorboard is installed, ``results.json`` (final evaluation,
wall time and its breakdown) and, every ``--save-freq`` env steps, a checkpoint (``checkpoint.zip``, its
replay buffer and, for a model-based learner, its synthetic buffer; each replaced atomically by the next).

Domain randomization (``--randomize narrow|wide|PARAM=LO:HI[:log] ...``, see
:mod:`sb3_uduc.evaluation.dr`): the model trains on ``make_env(--env, randomize=...)``, new physics at every
episode; the resolved ranges are written to ``config.yml`` (so ``--resume`` rebuilds the same randomized env)
and ``results.json``, the run folder is ``<env>-dr_<seed>``, and the final evaluation stays on the nominal,
unrandomized ``--env``.

Run folders are never overwritten: when ``<env>_<seed>`` already holds a run, the next free
``<env>_<seed>_<k>`` (k = 2, 3, ...) is used and printed. ``--resume RUN_FOLDER`` continues an interrupted
run from its checkpoint (model, replay buffers, schedule) to the ``n_timesteps`` in its ``config.yml``, with
SB3's resume semantics (``learn(reset_num_timesteps=False)``; the env is reset). The final evaluation plays
``--eval-episodes`` deterministic episodes on an env seeded with ``EVAL_SEED_OFFSET + seed``, so identical
models get identical scores.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback

from sb3_uduc.allocator import tune_malloc_from_env

__all__ = [
    "ALGOS",
    "DefaultsHelpFormatter",
    "TrainConfigError",
    "build_parser",
    "check_args",
    "main",
    "parse_hyperparams",
    "resolve_hyperparams",
    "run",
]


class TrainConfigError(ValueError):
    """The command line, zoo entry or env ID is invalid (raised before training starts)."""


#: The final evaluation's env is seeded with ``EVAL_SEED_OFFSET + --seed`` (apart from the training seeds).
EVAL_SEED_OFFSET = 10_000

#: File names of the rolling checkpoint inside a run folder.
CHECKPOINT_ZIP = "checkpoint.zip"
CHECKPOINT_BUFFER = "checkpoint_replay_buffer.pkl"

#: ``--algo`` choices: each learner's model-based version and its model-free algorithm with the same entry's
#: settings (see the module docstring).
ALGOS: tuple[str, ...] = (
    "sac_with_model",
    "sac",
    "td3_with_model",
    "td3",
    "tqc_with_model",
    "tqc",
    "crossq_with_model",
    "crossq",
)


def _learner(algo: str) -> tuple[Any, bool]:
    """``--algo`` -> (its :class:`~sb3_uduc.learners.Learner`, whether it is the model-based version)."""
    from sb3_uduc.learners import get_learner, learner_of_zoo_name

    if algo not in ALGOS:
        raise ValueError(f"unknown --algo {algo!r}; valid choices: {', '.join(ALGOS)}")
    if algo.endswith("_with_model"):
        return learner_of_zoo_name(algo), True
    return get_learner(algo), False


#: Constructor arguments the CLI sets from its own options (``--hyperparams`` must not set them).
_CLI_OWNED: dict[str, str] = {
    "seed": "--seed",
    "device": "--device",
    "verbose": "-v/--verbose",
    "zoo_variant": "--variant",
    "zoo_conf": "--conf",
}


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: X)`` to an option's help only where it adds something: not for ``None``, ``False``
    or empty defaults, and not when the help text already states the default.

    :param prog: program name (see :class:`argparse.HelpFormatter`)
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            default is None
            or default is False
            or (isinstance(default, (list, tuple)) and not default)
            or "default" in text.lower()
        ):
            return text
        return super()._get_help_string(action)


def parse_hyperparams(items: Sequence[str]) -> dict[str, Any]:
    """``key=value`` strings -> dict; values are parsed as YAML (``model_loss=nll``, ``rollout_schedule=[1,5,1,3]``).

    :param items: strings such as ``"learning_starts=1000"``
    :return: the parsed mapping
    :raises ValueError: for an item without ``=``
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--hyperparams items must look like key=value, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def resolve_hyperparams(
    env_id: str,
    conf: str | Path | None,
    variant: str | None,
    algo: str = "sac_with_model",
    overrides: Mapping[str, Any] | None = None,
) -> tuple[dict[str, Any], int | None]:
    """Constructor kwargs for ``algo`` from a zoo entry plus overrides.

    :param env_id: training env ID
    :param conf: zoo YAML (``None``: the learner's bundled one)
    :param variant: entry variant (``None``/``"paper"``, ``"cpu"``, ...)
    :param algo: an ``--algo`` choice (:data:`ALGOS`): a model-based learner (``"sac_with_model"``, ...) or
        a model-free one (``"sac"``, ...: keeps only the keyword arguments that algorithm accepts)
    :param overrides: applied last, checked and converted like the YAML values
        (:func:`sb3_uduc.hyperparams.validate_hyperparams`: ``policy_kwargs`` strings are evaluated, numeric
        strings become numbers)
    :return: ``(kwargs including "policy", n_timesteps or None)``
    :raises ValueError: for an unknown algo, an unknown override, an invalid value
        (:class:`~sb3_uduc.hyperparams.HyperparameterError`) or a model option with a model-free algo
    :raises ImportError: for ``tqc*`` / ``crossq*`` without sb3-contrib (the message names the extra)
    """
    from sb3_uduc.config import load_zoo_config
    from sb3_uduc.hyperparams import validate_hyperparams

    learner, model_based = _learner(algo)
    model_cls = learner.model_based_class()
    cfg = load_zoo_config(env_id, conf=conf, variant=variant, algo=learner.zoo_name)
    overrides = dict(overrides or {})
    model_cls.check_kwargs({k: v for k, v in overrides.items() if k not in ("policy", "n_timesteps")})
    overrides = validate_hyperparams(overrides, where="hyperparameter overrides")
    free_names = {*learner.model_free_kwarg_names(), "policy", "n_timesteps"}
    if not model_based:
        model_only = sorted(set(overrides) - free_names)
        if model_only:
            origin = "Stable-Baselines3" if not learner.contrib else "sb3-contrib"
            raise ValueError(
                f"--algo {algo} ({origin}'s {learner.label}, no dynamics model) does not take "
                f"{', '.join(map(repr, model_only))}: {model_cls.__name__} option(s), use --algo {learner.zoo_name}"
            )
    cfg.update(overrides)
    n_timesteps = cfg.pop("n_timesteps", None)
    kwargs: dict[str, Any] = {"policy": cfg.pop("policy", "MlpPolicy"), **cfg}
    if not model_based:  # the same entry's agent settings; its model options are dropped
        kwargs = {k: v for k, v in kwargs.items() if k in free_names}
    return kwargs, None if n_timesteps is None else int(n_timesteps)


def build_parser() -> argparse.ArgumentParser:
    """The ``train`` argument parser.

    :return: parser
    """
    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc train",
        description="Train a model-based learner (MBPO + nll/l2/fdiv/uduc ensemble loss on SAC, TD3, TQC or "
        "CrossQ: --algo <learner>_with_model) or the model-free learner (--algo <learner>) from a zoo config.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "--env",
        default=None,
        help="env ID, e.g. UDUC/WalkerStand-v0 (perturbed IDs allowed); required unless --resume",
    )
    p.add_argument(
        "--resume",
        default=None,
        metavar="RUN_FOLDER",
        help="continue the run in RUN_FOLDER from its checkpoint (its config.yml fixes env, algo and steps)",
    )
    p.add_argument(
        "--save-freq",
        type=int,
        default=None,
        help="env steps between checkpoints, 0: none (default: a tenth of the run, at least 1000)",
    )
    p.add_argument(
        "--conf",
        default=None,
        help="zoo YAML (default: the learner's bundled zoo_configs/<learner>_with_model.yml, e.g. "
        "zoo_configs/sac_with_model.yml)",
    )
    p.add_argument("--variant", default=None, help="entry variant: paper (default, Table 4/5) or cpu")
    p.add_argument(
        "--algo",
        default="sac_with_model",
        choices=ALGOS,
        help="learner: <learner>_with_model is MBPO on that learner, <learner> alone the model-free algorithm "
        "(tqc and crossq need the [contrib] extra)",
    )
    p.add_argument(
        "--model-loss",
        default=None,
        help="override model_loss: nll, l2, fdiv or uduc (model-based --algo only; default: the entry's)",
    )
    p.add_argument(
        "-n",
        "--n-timesteps",
        type=int,
        default=None,
        help="training steps, > 0 (default: the entry's n_timesteps)",
    )
    p.add_argument(
        "--randomize",
        nargs="+",
        default=None,
        metavar="RANGE",
        help="train with domain randomization (new physics at every episode; suite envs only). RANGE: a name "
        "(narrow: a third of each test range around the nominal value; wide: Table 1's whole test range; both "
        "draw every parameter of the task) or PARAM=LO:HI[:log] items, e.g. thigh_length=0.15:0.4 "
        "joint_damping=0.1:3.4:log (unlisted parameters stay nominal). The final evaluation stays on the "
        "nominal env",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (>= 0)")
    p.add_argument(
        "--hyperparams",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="override the entry's hyperparameters (YAML values), e.g. learning_starts=500 model_lr=1e-3",
    )
    p.add_argument("--log-folder", default="logs", help="output root")
    p.add_argument("--device", default="cpu", help="torch device")
    p.add_argument("--eval-episodes", type=int, default=5, help="episodes of the final evaluation (0: none)")
    p.add_argument("--log-interval", type=int, default=1, help="write a log row every N episodes")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--save-replay-buffer", action="store_true", help="also save the real replay buffer")
    p.add_argument("-v", "--verbose", type=int, default=0, help="SB3 verbosity (1: print logs to stdout)")
    return p


def check_args(args: argparse.Namespace) -> None:
    """Check the parsed options that argparse cannot (ranges, --model-loss with a model-free --algo).

    :param args: parsed :func:`build_parser` arguments
    :raises ValueError: naming the option, the value and what it accepts
    """
    if args.env is None and args.resume is None:
        raise ValueError("--env is required (or --resume RUN_FOLDER to continue a run)")
    bounds = (
        ("--save-freq", args.save_freq, 0),
        ("-n/--n-timesteps", args.n_timesteps, 1),
        ("--seed", args.seed, 0),
        ("--eval-episodes", args.eval_episodes, 0),
        ("--log-interval", args.log_interval, 1),
        ("--threads", args.threads, 1),
        ("-v/--verbose", args.verbose, 0),
    )
    for option, value, lo in bounds:
        if value is not None and value < lo:
            raise ValueError(f"{option} must be an integer >= {lo}, got {value}")
    if args.model_loss is not None:
        from sb3_uduc.hyperparams import HYPERPARAMETERS, validate_hyperparams

        if not args.algo.endswith("_with_model"):
            raise ValueError(
                f"--model-loss {args.model_loss} needs --algo {args.algo}_with_model (--algo {args.algo} has no "
                f"dynamics model); --model-loss accepts {HYPERPARAMETERS['model_loss'].expected}"
            )
        validate_hyperparams({"model_loss": args.model_loss}, where="--model-loss")


def _slug(env_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", env_id).strip("_")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train and evaluate as configured by parsed ``args``.

    :param args: parsed :func:`build_parser` arguments
    :return: the results written to ``results.json``
    """
    import torch
    from rich.console import Console
    from rich.table import Table
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_uduc.envs import make_env
    from sb3_uduc.evaluation.dr import describe_dr_ranges

    console = Console()
    try:
        check_args(args)
        torch.set_num_threads(int(args.threads))
        model, n_timesteps, run_dir = _resume(args) if args.resume is not None else _setup(args)
    except (KeyError, ValueError, TypeError, FileNotFoundError, ImportError) as exc:
        msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        raise TrainConfigError(msg) from exc
    done = int(model.num_timesteps)
    formats = ["csv"] + (["stdout"] if args.verbose else [])
    has_tb = importlib.util.find_spec("tensorboard") is not None
    if has_tb:
        formats.append("tensorboard")
    model.set_logger(configure(str(run_dir), formats))
    dr_ranges = getattr(args, "dr_ranges", None)
    console.print(
        f"[bold]{args.algo}[/bold] on [cyan]{args.env}[/cyan] for {n_timesteps} steps "
        f"(variant {args.variant or 'paper'}, seed {args.seed}) -> {run_dir}"
        + (f"\n  domain randomization: {describe_dr_ranges(dr_ranges)}" if dr_ranges else "")
        + (f"  [yellow]resumed at step {done}[/yellow]" if done else "")
        + ("" if has_tb else "  [dim](tensorboard not installed: csv logs only)[/dim]")
    )
    save_freq = args.save_freq if args.save_freq is not None else max(1000, n_timesteps // 10)
    callback = RunCheckpoint(run_dir, save_freq) if save_freq > 0 else None
    t0 = time.perf_counter()
    model.learn(
        total_timesteps=n_timesteps - done,
        callback=callback,
        log_interval=args.log_interval,
        progress_bar=not args.no_progress,
        reset_num_timesteps=done == 0,
    )
    wall = time.perf_counter() - t0
    model.dump_logs()  # a last row with the final model/* and train/* values
    model.save(run_dir / "model.zip")
    if args.save_replay_buffer:
        model.save_replay_buffer(run_dir / "replay_buffer.pkl")

    timings: dict[str, float] = dict(getattr(model, "timings", {}))
    results: dict[str, Any] = {
        "env": args.env,
        "algo": args.algo,
        "variant": args.variant or "paper",
        "seed": args.seed,
        "n_timesteps": n_timesteps,
        "wall_time_s": wall,
        "timings": timings,
    }
    if dr_ranges:
        results["randomize"] = dr_ranges
    if done:
        results["resumed_at"] = done
    if args.eval_episodes > 0:  # on the nominal env, also after domain randomization
        eval_env = DummyVecEnv([lambda: Monitor(make_env(args.env))])
        eval_env.seed(EVAL_SEED_OFFSET + int(args.seed))
        mean, std = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True)
        assert isinstance(mean, float) and isinstance(std, float)
        results.update(
            {
                "eval_mean_return": float(mean),
                "eval_std_return": float(std),
                "eval_episodes": args.eval_episodes,
                "eval_seed": EVAL_SEED_OFFSET + int(args.seed),
            }
        )
    (run_dir / "results.json").write_text(json.dumps(results, indent=2))

    table = Table(title=f"{args.algo} on {args.env}")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("env steps", str(n_timesteps))
    table.add_row("wall time (s)", f"{wall:.1f}")
    for key, value in timings.items():
        table.add_row(f"  {key} (s)", f"{value:.1f}")
    if "eval_mean_return" in results:
        table.add_row(
            f"eval return ({args.eval_episodes} ep.)",
            f"{results['eval_mean_return']:.1f} ± {results['eval_std_return']:.1f}",
        )
    table.add_row("output", str(run_dir))
    console.print(table)
    return results


def _setup(args: argparse.Namespace) -> tuple[Any, int, Path]:
    """Resolve the hyperparameters and build the env and the model (all configuration errors happen here)."""
    from stable_baselines3.common.monitor import Monitor

    from sb3_uduc.hyperparams import validate_hyperparams
    from sb3_uduc.learners import make_model_free

    overrides = parse_hyperparams(args.hyperparams)
    owned = [f"{k!r} (use {_CLI_OWNED[k]})" for k in overrides if k in _CLI_OWNED]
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
    args.dr_ranges = _randomize_ranges(args.env, args.randomize)
    dr = {"randomize": args.dr_ranges} if args.dr_ranges else {}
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
                **dr,
                **_plain(kwargs),
            },
            sort_keys=False,
        )
    )
    env = Monitor(_train_env(args.env, args.dr_ranges), str(run_dir / "monitor.csv"))
    policy = kwargs.pop("policy")
    learner, model_based = _learner(args.algo)
    common = {"seed": args.seed, "device": args.device, "verbose": args.verbose}
    if model_based:
        model: Any = learner.model_based_class()(policy, env, zoo_variant=None, **common, **kwargs)
    else:
        model = make_model_free(learner.name, policy, env, **common, **kwargs)
    return model, n_timesteps, run_dir


def _randomize_ranges(env_id: str, items: Sequence[str] | None) -> dict[str, list[Any]] | None:
    """``--randomize`` items -> the resolved DR ranges (``None`` without the option), checked before any run
    folder or env exists."""
    if not items:
        return None
    from sb3_uduc.envs import EnvSpecError, parse_env_id
    from sb3_uduc.evaluation.dr import parse_dr_items, resolve_dr_ranges

    try:
        task, fixed = parse_env_id(env_id)
    except EnvSpecError as exc:
        raise ValueError(
            f"--randomize needs a suite env ID (UDUC/WalkerStand-v0, UDUC/CartpoleBalance-v0, ...), got --env "
            f"{env_id!r}: {exc}"
        ) from None
    return resolve_dr_ranges(task, parse_dr_items(items), fixed=fixed, where="--randomize")


def _train_env(env_id: str, dr_ranges: Mapping[str, Sequence[Any]] | None) -> Any:
    """The training env: ``env_id``, randomized over ``dr_ranges`` when given."""
    from sb3_uduc.envs import make_env

    if dr_ranges:
        return make_env(env_id, randomize={k: tuple(v) for k, v in dr_ranges.items()})
    return make_env(env_id)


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


def _resume(args: argparse.Namespace) -> tuple[Any, int, Path]:
    """Load the checkpoint of ``args.resume`` (model, replay buffer, synthetic buffer) and its config."""
    from stable_baselines3.common.monitor import Monitor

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
    given = _randomize_ranges(args.env, getattr(args, "randomize", None))
    if given is not None and given != args.dr_ranges:
        raise ValueError(
            f"--resume {args.resume}: --randomize {' '.join(args.randomize)} contradicts the run's "
            f"{'ranges ' + json.dumps(args.dr_ranges) if args.dr_ranges else 'nominal training (no --randomize)'}"
            " (drop --randomize: the run's config.yml fixes it)"
        )
    env = Monitor(_train_env(args.env, args.dr_ranges), str(run_dir / "monitor.csv"), override_existing=False)
    learner, model_based = _learner(args.algo)
    cls: Any = learner.model_based_class() if model_based else learner.model_free_class()
    model = cls.load(run_dir / CHECKPOINT_ZIP, env=env, device=args.device)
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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_uduc train``.

    :param argv: arguments without the program name (default: ``sys.argv[2:]`` via the dispatcher)
    :return: exit code (0 on success, 2 on a configuration error, printed as one line)
    """
    import sys

    args = build_parser().parse_args(None if argv is None else list(argv))
    tune_malloc_from_env()
    try:
        run(args)
    except TrainConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
