"""Run rl_zoo3's training script with the model-based learners in its algorithm table (optional ``[zoo]`` extra).

Install the extra from a clone of this repository (the package is not on a package index)::

    pip install -e ".[zoo]"       # rl_zoo3 and tensorboard

Usage (any rl_zoo3 ``train.py`` option works; ``--variant`` is added)::

    python -m sb3_uduc.zoo --algo sac_with_model --env UDUC/WalkerStand-v0 --variant cpu -n 20000 --progress

* ``--algo`` defaults to ``sac_with_model``, i.e. :class:`sb3_uduc.SACWithModel`; ``td3_with_model``,
  ``tqc_with_model`` and ``crossq_with_model`` (the last two with the ``[contrib]`` extra) are registered too,
  and rl_zoo3's own algorithms stay available;
* ``--algo sac|td3|tqc|crossq`` (the model-free algorithms) on a suite ID or with ``--variant`` take the
  entry of ``<algo>_with_model``'s config with its model options dropped, exactly as ``python -m sb3_uduc
  train --algo <algo>`` does (:func:`model_free_zoo_entry`; TD3's ``exploration_noise`` becomes rl_zoo3's
  ``noise_type: normal`` / ``noise_std``), so both command lines accept the same algorithms and variants;
* ``--conf-file`` defaults to the learner's bundled ``zoo_configs/<algo>.yml`` (rl_zoo3 reads it as is);
* ``--variant NAME`` picks the ``<env>@NAME`` entry of that file: rl_zoo3 looks entries up by the bare env
  ID, so the launcher writes that one entry under the env ID into a temporary YAML and passes it on (the
  same happens for perturbed suite IDs, which use their nominal task's entry);
* ``--seed`` defaults to 0 (rl_zoo3 alone draws a random seed; ``--seed -1`` still asks it for one);
* ``-P/--progress`` (a progress bar) and ``-tb/--tensorboard-log DIR`` (tensorboard event files, which need
  the ``tensorboard`` package of the ``[zoo]`` extra) are rl_zoo3's own options, listed in ``--help``.

Importing :mod:`sb3_uduc` registers the ``UDUC/...`` IDs; other perturbed IDs are registered on demand.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from sb3_uduc.allocator import tune_malloc_from_env
from sb3_uduc.registry import ZOO_NAMES

__all__ = [
    "ALGO_NAME",
    "DEFAULT_SEED",
    "MODEL_BASED_ALGOS",
    "RL_ZOO3_KEYS",
    "build_rl_zoo3_argv",
    "main",
    "model_free_zoo_entry",
    "register_with_rl_zoo3",
]

#: Name of SACWithModel in rl_zoo3's algorithm table (the launcher's default ``--algo``).
ALGO_NAME = "sac_with_model"

#: The model-based learners' names in rl_zoo3's algorithm table (each has its bundled zoo config).
MODEL_BASED_ALGOS: tuple[str, ...] = ZOO_NAMES

#: Keys of an rl_zoo3 entry that rl_zoo3 reads itself instead of passing them to the algorithm's constructor
#: (``ExperimentManager._preprocess_hyperparams`` and ``_preprocess_normalization`` of rl_zoo3 2.x).
RL_ZOO3_KEYS: tuple[str, ...] = (
    "n_timesteps",
    "policy",
    "n_envs",
    "env_kwargs",
    "monitor_kwargs",
    "normalize",
    "frame_stack",
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
    "noise_type",
    "noise_std",
)

#: Seed used when ``--seed`` is not given (rl_zoo3's own default, -1, draws a random one).
DEFAULT_SEED = 0

_INSTALL_HINT = 'pip install -e ".[zoo]" in a clone of sb3-uduc (or pip install rl_zoo3)'


class LauncherError(ValueError):
    """A launcher option is invalid (exit code 2, one line on stderr)."""


def register_with_rl_zoo3() -> None:
    """Add the model-based learners to ``rl_zoo3.utils.ALGOS`` (idempotent; TQC's and CrossQ's only when
    sb3-contrib is installed -- rl_zoo3 needs it anyway).

    :raises ImportError: when rl_zoo3 is not installed (``pip install -e ".[zoo]"`` in a clone)
    """
    try:
        from rl_zoo3.utils import ALGOS
    except ImportError as exc:
        raise ImportError(f"rl_zoo3 is not installed: {_INSTALL_HINT}") from exc
    from sb3_uduc.learners import LEARNERS

    for learner in LEARNERS.values():
        if learner.available():
            ALGOS[learner.zoo_name] = learner.model_based_class()


def model_free_zoo_entry(algo: str, entry: Mapping[str, Any]) -> dict[str, Any]:
    """A model-based learner's zoo entry, as rl_zoo3 reads it, for its model-free algorithm.

    The model options are dropped by the filter of ``train --algo <algo>``
    (:meth:`~sb3_uduc.learners.Learner.model_free_options`), rl_zoo3's own keys (:data:`RL_ZOO3_KEYS`) are
    kept, and TD3's ``exploration_noise`` becomes rl_zoo3's ``noise_type: normal`` / ``noise_std`` (the
    ``NormalActionNoise`` that ``train --algo td3`` builds) unless the entry sets ``noise_type`` itself.

    :param algo: a model-free learner: ``"sac"``, ``"td3"``, ``"tqc"`` or ``"crossq"``
    :param entry: the raw entry (:func:`sb3_uduc.config.raw_zoo_entry`)
    :return: the entry rl_zoo3's ``algo`` accepts
    :raises ValueError: for another ``algo`` (the message lists the valid ones)
    """
    from sb3_uduc.learners import get_learner

    out = get_learner(algo).model_free_options(entry, keep=RL_ZOO3_KEYS)
    noise = out.pop("exploration_noise", None)
    if noise and "noise_type" not in out:
        out.update(noise_type="normal", noise_std=float(noise))
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sb3_uduc.zoo",
        description="rl_zoo3's train.py with SACWithModel registered as 'sac_with_model' (and TD3WithModel, "
        "TQCWithModel, CrossQWithModel as td3_with_model, tqc_with_model, crossq_with_model) and the learner's "
        "bundled zoo config as the default --conf-file. Needs the [zoo] extra: " + _INSTALL_HINT + ".",
        epilog="Every other rl_zoo3 train.py option passes through unchanged, e.g. -n/--n-timesteps, "
        "--eval-freq (-1: no evaluation), -f/--log-folder (default logs), -params/--hyperparams key:value, "
        "--env-kwargs, --device, --verbose; `python -m rl_zoo3.train --help` lists them all.",
        allow_abbrev=False,  # an abbreviated option belongs to rl_zoo3, which expands it itself
    )
    p.add_argument(
        "--algo",
        default=ALGO_NAME,
        help="algorithm from rl_zoo3's table (default: %(default)s = sb3_uduc.SACWithModel; also "
        "td3_with_model, tqc_with_model, crossq_with_model; sac, td3, tqc, crossq take the model-based "
        "learner's entries with the model options dropped, as in `python -m sb3_uduc train`)",
    )
    p.add_argument(
        "--env",
        metavar="ENV_ID",
        help="env ID: a suite ID such as UDUC/WalkerStand-v0 (perturbed IDs like "
        "UDUC/WalkerStand-thigh0.4-v0 are registered on demand) or any gymnasium ID "
        "(not given: rl_zoo3's CartPole-v1)",
    )
    p.add_argument(
        "--variant",
        metavar="NAME",
        help="use the '<env>@NAME' entry of the config, e.g. cpu (not given: the un-suffixed paper entry); "
        "needs --env",
    )
    p.add_argument(
        "-conf",
        "--conf-file",
        metavar="YAML",
        help="hyperparameter YAML in rl_zoo3's format (not given: sb3_uduc/zoo_configs/<algo>.yml for the "
        "model-based learners, e.g. sac_with_model.yml, and <algo>_with_model.yml for sac, td3, tqc, crossq "
        "on a suite ID or with --variant; rl_zoo3's own files otherwise)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEED,
        help="random seed (default: %(default)s; -1: let rl_zoo3 draw a random one, its own default)",
    )
    p.add_argument(
        "-P",
        "--progress",
        action="store_true",
        help="show a progress bar during training (rl_zoo3's option; tqdm + rich)",
    )
    p.add_argument(
        "-tb",
        "--tensorboard-log",
        metavar="DIR",
        help="also write tensorboard event files under DIR (rl_zoo3's option; needs the tensorboard "
        "package, part of the [zoo] extra; not given: no tensorboard logs)",
    )
    return p


def build_rl_zoo3_argv(argv: Sequence[str]) -> tuple[list[str], str | None]:
    """Translate the launcher's arguments into rl_zoo3 ``train.py`` arguments.

    :param argv: the launcher's arguments (without the program name)
    :return: ``(rl_zoo3 arguments, temporary YAML to delete afterwards or None)``
    :raises LauncherError: for ``--variant`` without ``--env`` or a missing/invalid zoo entry
    :raises SystemExit: for ``--help`` (code 0) or an invalid value of a launcher option (code 2)
    """
    from sb3_uduc.config import DEFAULT_ALGO, config_key, default_conf, raw_zoo_entry
    from sb3_uduc.envs import ensure_registered, is_uduc_id, register_envs
    from sb3_uduc.learners import LEARNERS

    register_envs()  # the UDUC/... IDs (idempotent: importing the package registered them already)
    opts, rest = _parser().parse_known_args(list(argv))
    env_id: str | None = opts.env
    conf: str | None = opts.conf_file
    if opts.variant is not None and env_id is None:
        raise LauncherError("--variant needs --env")
    model_free = opts.algo in LEARNERS  # rl_zoo3's sac, td3, tqc, crossq: our entries, model options dropped
    if opts.variant is not None and conf is None and not (model_free or opts.algo in MODEL_BASED_ALGOS):
        valid = ", ".join([*MODEL_BASED_ALGOS, *LEARNERS])
        raise LauncherError(
            f"--variant picks an entry of the bundled model-based configs, which have none for --algo "
            f"{opts.algo!r}; valid --algo choices with --variant: {valid} (or give --conf-file)"
        )
    is_suite = env_id is not None and is_uduc_id(env_id)
    if env_id is not None and is_suite:
        env_id = ensure_registered(env_id)
    tmp_path = None
    if opts.algo in MODEL_BASED_ALGOS:
        algo = opts.algo
    else:
        algo = LEARNERS[opts.algo].zoo_name if model_free else DEFAULT_ALGO
    if env_id is not None and (
        opts.variant is not None or config_key(env_id) != env_id or (model_free and is_suite)
    ):
        # rl_zoo3 looks the bare env ID up: write the chosen entry (variant / nominal task) under it.
        try:
            entry = raw_zoo_entry(env_id, conf=conf, variant=opts.variant, algo=algo)
        except (KeyError, ValueError, FileNotFoundError) as exc:
            raise LauncherError(str(exc)) from None
        if model_free:
            entry = model_free_zoo_entry(opts.algo, entry)
        with tempfile.NamedTemporaryFile("w", suffix=".yml", delete=False) as fh:
            yaml.safe_dump({env_id: entry}, fh, sort_keys=False)
            tmp_path = fh.name
        conf = tmp_path
    elif conf is None and opts.algo in MODEL_BASED_ALGOS:
        conf = str(default_conf(opts.algo))
    out = ["--algo", opts.algo, "--seed", str(opts.seed)]
    if env_id is not None:
        out += ["--env", env_id]
    if conf is not None:
        out += ["--conf-file", conf]
    if opts.progress:
        out.append("--progress")
    if opts.tensorboard_log is not None:
        out += ["--tensorboard-log", opts.tensorboard_log]
    return out + rest, tmp_path


def main(argv: Sequence[str] | None = None) -> int:
    """Run rl_zoo3's ``train()`` with the model-based learners registered.

    :param argv: rl_zoo3 ``train.py`` arguments plus ``--variant`` (default: ``sys.argv[1:]``)
    :return: exit code (0 also for ``--help``; 1: rl_zoo3 missing; 2: bad launcher options)
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in args):
        _parser().print_help()  # works without rl_zoo3
        return 0
    tune_malloc_from_env()
    try:
        register_with_rl_zoo3()
    except ImportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    import rl_zoo3.train

    try:
        new_args, tmp_path = build_rl_zoo3_argv(args)
    except ValueError as exc:  # LauncherError, EnvSpecError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # argparse: bad value of a launcher option (message already printed)
        return exc.code if isinstance(exc.code, int) else 2
    old_argv = sys.argv
    sys.argv = ["rl_zoo3-train", *new_args]
    try:
        rl_zoo3.train.train()
    finally:
        sys.argv = old_argv
        if tmp_path is not None:
            os.unlink(tmp_path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
