"""The ``train`` command line: its options (:func:`build_parser`), their checks and ``--hyperparams`` parsing."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import yaml

from sb3_uduc.registry import ALGO_NAMES

__all__ = [
    "ALGOS",
    "CLI_OWNED",
    "DefaultsHelpFormatter",
    "build_parser",
    "check_args",
    "parse_hyperparams",
]

#: ``--algo`` choices: each learner's model-based version and its model-free algorithm with the same entry's
#: settings (see :mod:`sb3_uduc.train`).
ALGOS: tuple[str, ...] = ALGO_NAMES


#: Constructor arguments the CLI sets from its own options (``--hyperparams`` must not set them).
CLI_OWNED: dict[str, str] = {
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
    p.add_argument(
        "--device",
        default="cpu",
        help="torch device: cpu, cuda, cuda:N or auto (cuda where available); cuda on a machine without CUDA "
        "warns and runs on the CPU; config.yml records the device used",
    )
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
        from sb3_uduc.dynamics.losses import LOSS_NAMES
        from sb3_uduc.hyperparams.schema import validate_hyperparams

        if not args.algo.endswith("_with_model"):
            raise ValueError(
                f"--model-loss {args.model_loss} needs --algo {args.algo}_with_model (--algo {args.algo} has no "
                f"dynamics model); --model-loss accepts a model loss name (valid choices: {', '.join(LOSS_NAMES)})"
            )
        validate_hyperparams({"model_loss": args.model_loss}, where="--model-loss")
