"""Run rl_zoo3's training script with ``SACWithModel`` in its algorithm table (optional ``[zoo]`` extra).

Usage (any rl_zoo3 ``train.py`` option works; two are added)::

    python -m sb3_uduc.zoo --algo sac_with_model --env UDUC/WalkerStand-v0 --variant cpu -n 20000

* ``--algo sac_with_model`` is :class:`sb3_uduc.SACWithModel` (rl_zoo3's own algorithms stay available);
* ``--conf-file`` defaults to the bundled ``zoo_configs/sac_with_model.yml`` (rl_zoo3 reads it as is);
* ``--variant NAME`` picks the ``<env>@NAME`` entry of that file: rl_zoo3 looks entries up by the bare env
  ID, so the launcher writes that one entry under the env ID into a temporary YAML and passes it on (the
  same happens for perturbed suite IDs, which use their nominal task's entry).

Importing :mod:`sb3_uduc` registers the ``UDUC/...`` IDs; other perturbed IDs are registered on demand.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Sequence

import yaml

from sb3_uduc.allocator import tune_malloc_from_env

__all__ = ["ALGO_NAME", "main", "register_with_rl_zoo3"]

#: Name of SACWithModel in rl_zoo3's algorithm table.
ALGO_NAME = "sac_with_model"


def register_with_rl_zoo3() -> None:
    """Add ``SACWithModel`` to ``rl_zoo3.utils.ALGOS`` (idempotent).

    :raises ImportError: when rl_zoo3 is not installed (``pip install "sb3-uduc[zoo]"``)
    """
    try:
        from rl_zoo3.utils import ALGOS
    except ImportError as exc:
        raise ImportError(
            'rl_zoo3 is not installed: pip install "sb3-uduc[zoo]" (or pip install rl_zoo3)'
        ) from exc
    from sb3_uduc.sac_with_model import SACWithModel

    ALGOS[ALGO_NAME] = SACWithModel


def _pop_option(args: list[str], *names: str) -> str | None:
    """Remove ``--name VALUE`` / ``--name=VALUE`` from ``args``; return VALUE (last one wins)."""
    value = None
    out: list[str] = []
    i = 0
    while i < len(args):
        arg = args[i]
        key, eq, val = arg.partition("=")
        if key in names:
            if eq:
                value = val
                i += 1
                continue
            if i + 1 >= len(args):
                raise SystemExit(f"error: {arg} needs a value")
            value = args[i + 1]
            i += 2
            continue
        out.append(arg)
        i += 1
    args[:] = out
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Run rl_zoo3's ``train()`` with SACWithModel registered.

    :param argv: rl_zoo3 ``train.py`` arguments plus ``--variant`` (default: ``sys.argv[1:]``)
    :return: exit code
    """
    args = list(sys.argv[1:] if argv is None else argv)
    tune_malloc_from_env()
    try:
        register_with_rl_zoo3()
    except ImportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    import rl_zoo3.train

    import sb3_uduc  # noqa: F401  (registers the UDUC/... IDs)
    from sb3_uduc.config import DEFAULT_CONF, config_key, raw_zoo_entry
    from sb3_uduc.envs import ensure_registered, is_uduc_id

    variant = _pop_option(args, "--variant")
    conf = _pop_option(args, "-conf", "--conf-file")
    env_id = _pop_option(args, "--env")
    algo = _pop_option(args, "--algo")
    if algo is None:
        algo = ALGO_NAME
    if env_id is not None and is_uduc_id(env_id):
        env_id = ensure_registered(env_id)
    tmp_path = None
    if variant is not None and env_id is None:
        print("error: --variant needs --env", file=sys.stderr)
        return 2
    if env_id is not None and (variant is not None or config_key(env_id) != env_id):
        # rl_zoo3 looks the bare env ID up: write the chosen entry (variant / nominal task) under it.
        try:
            entry = raw_zoo_entry(env_id, conf=conf, variant=variant)
        except (KeyError, ValueError, FileNotFoundError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        with tempfile.NamedTemporaryFile("w", suffix=".yml", delete=False) as fh:
            yaml.safe_dump({env_id: entry}, fh, sort_keys=False)
            tmp_path = fh.name
        conf = tmp_path
    elif conf is None and algo == ALGO_NAME:
        conf = str(DEFAULT_CONF)
    new_args = ["--algo", algo]
    if env_id is not None:
        new_args += ["--env", env_id]
    if conf is not None:
        new_args += ["--conf-file", conf]
    old_argv = sys.argv
    sys.argv = ["rl_zoo3-train", *new_args, *args]
    try:
        rl_zoo3.train.train()
    finally:
        sys.argv = old_argv
        if tmp_path is not None:
            os.unlink(tmp_path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
