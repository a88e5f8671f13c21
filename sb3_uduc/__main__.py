"""Command line: ``python -m sb3_uduc {train,eval,video,cartpole,cartpole-regime} ...`` (also installed as ``sb3-uduc``)."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

#: sub-command -> (module, one-line help). Each module exposes ``main(argv: list[str] | None) -> int``.
COMMANDS: dict[str, tuple[str, str]] = {
    "train": (
        "sb3_uduc.train",
        "train a model-based learner (SAC/TD3/TQC/CrossQ + MBPO) or its model-free algorithm from a zoo config",
    ),
    "eval": ("sb3_uduc.evaluation.cli", "robustness sweep: train on nominal, test on perturbed tasks"),
    "video": (
        "sb3_uduc.video",
        "record deterministic episodes of a saved model to MP4/GIF, several envs side by side ([video] extra)",
    ),
    "cartpole": ("sb3_uduc.experiments.cartpole.cli", "the cart-pole study (physics ensemble + CEM-MPC)"),
    "cartpole-regime": (
        "sb3_uduc.experiments.cartpole_regime.cli",
        "the cart-pole regime study: members' noise x epochs, seeds, paired differences, ablations",
    ),
    "model-check": (
        "sb3_uduc.model_check.cli",
        "fit ensembles with several losses on one policy's data and score them on perturbed tasks",
    ),
    "tune-reg": (
        "sb3_uduc.model_check.tune_cli",
        "the paper's coefficient protocol, automated: model-level screen, RL confirmation, choice",
    ),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch to a sub-command.

    :param argv: command-line arguments without the program name (default: ``sys.argv[1:]``)
    :return: the process exit code
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help") or args[0] not in COMMANDS:
        lines = [f"  {name:<15} {help_}" for name, (_, help_) in COMMANDS.items()]
        msg = (
            "usage: python -m sb3_uduc {"
            + ",".join(COMMANDS)
            + "} [options]\n\ncommands:\n"
            + "\n".join(lines)
        )
        if args and args[0] not in ("-h", "--help"):
            print(f"unknown command {args[0]!r}; valid commands: {', '.join(COMMANDS)}\n", file=sys.stderr)
            print(msg, file=sys.stderr)
            return 2
        print(msg)
        return 0
    module = importlib.import_module(COMMANDS[args[0]][0])
    return int(module.main(args[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
