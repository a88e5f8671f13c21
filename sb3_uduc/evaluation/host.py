"""Where a result was computed: the CPU model and the code's git commit, recorded in every row of a study.

Cells of one study may be computed in several sessions, on hosts that differ by up to 3x in speed and from
worktrees of different commits; each row says which (a commit with uncommitted changes is marked ``-dirty``).
"""

from __future__ import annotations

import functools
import platform
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["VERSIONED_PACKAGES", "code_version", "cpu_model", "host_record", "package_versions"]

#: Packages whose version can change a cell's numbers (physics, learner, numerics), recorded in training rows.
VERSIONED_PACKAGES: tuple[str, ...] = (
    "sb3-uduc",
    "mujoco",
    "dm-control",
    "torch",
    "stable-baselines3",
    "gymnasium",
    "shimmy",
    "numpy",
)


def package_versions() -> dict[str, str | None]:
    """The installed versions of :data:`VERSIONED_PACKAGES` (``None`` for one that is not installed).

    Training rows record them (``versions``): cells of one study computed in several sessions may run on
    different installs, and a MuJoCo or torch upgrade can change the numbers.

    :return: package name -> version
    """
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


@functools.cache
def cpu_model() -> str:
    """The CPU's model name with its family and model numbers (``/proc/cpuinfo``; else ``platform``).

    :return: e.g. ``"AMD EPYC 7B13 (family 25, model 1)"``
    """
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            info = dict(ln.split(":", 1) for ln in f.read().split("\n\n")[0].splitlines() if ":" in ln)
    except OSError:
        return cpu
    info = {k.strip(): v.strip() for k, v in info.items()}
    cpu = info.get("model name", cpu)
    if "cpu family" in info:
        cpu += f" (family {info['cpu family']}, model {info.get('model', '?')})"
    return cpu


@functools.cache
def code_version() -> str:
    """The git commit of the imported ``sb3_uduc`` package (``-dirty`` with uncommitted changes to it), or the
    package version outside a clone.

    :return: short commit hash or version string
    """
    here = Path(__file__).resolve().parents[1]
    try:
        code = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "."], cwd=here, capture_output=True, text=True, timeout=10
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        from sb3_uduc.version import __version__

        return __version__
    return f"{code}-dirty" if dirty else code


def host_record() -> dict[str, Any]:
    """The CPU model, the code's commit and the package versions.

    :return: ``{"cpu": ..., "code": ..., "versions": {...}}``
    """
    return {"cpu": cpu_model(), "code": code_version(), "versions": package_versions()}
