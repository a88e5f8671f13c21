"""Packaging: the wheel carries the zoo YAML, setuptools does not warn, extras are declared."""

from __future__ import annotations

import configparser
import importlib.resources
import importlib.util
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_bundled_yaml_is_found_through_the_package():
    from sb3_uduc.config import DEFAULT_CONF

    resource = importlib.resources.files("sb3_uduc") / "zoo_configs" / "sac_with_model.yml"
    assert resource.is_file()
    assert Path(str(resource)).resolve() == DEFAULT_CONF.resolve()
    assert "UDUC/WalkerStand-v0" in resource.read_text()


def test_extras_declare_tensorboard():
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    extras = cfg["options.extras_require"]
    for extra in ("zoo", "dev", "tensorboard"):
        assert "tensorboard" in extras[extra], extra
    assert "rl_zoo3" in extras["zoo"]


def test_video_extra_is_optional_and_in_dev():
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    for extra in ("video", "dev"):
        assert (
            "imageio>=" in cfg["options.extras_require"][extra]
            and "imageio-ffmpeg" in cfg["options.extras_require"][extra]
        )
    assert "imageio" not in cfg["options"]["install_requires"]


def _can_build_wheels() -> bool:
    try:  # setuptools >= 70.1 builds wheels itself; older ones need the wheel package
        return importlib.util.find_spec("setuptools.command.bdist_wheel") is not None or (
            importlib.util.find_spec("wheel") is not None
        )
    except ModuleNotFoundError:  # no setuptools at all
        return False


@pytest.mark.skipif(not _can_build_wheels(), reason="building a wheel needs setuptools (and wheel if old)")
def test_wheel_contains_the_yaml_without_setuptools_warnings(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("setup.cfg", "pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(
        REPO / "sb3_uduc", src / "sb3_uduc", ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
    )
    dist = tmp_path / "dist"
    code = f"from setuptools import build_meta; print(build_meta.build_wheel({str(dist)!r}))"
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=src, capture_output=True, text=True, timeout=300, check=False
    )
    assert result.returncode == 0, result.stderr
    log = result.stdout + result.stderr
    assert "zoo_configs" not in log or "absent from the `packages`" not in log, log
    assert "importable package" not in log, log
    wheel = dist / result.stdout.strip().splitlines()[-1]
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "sb3_uduc/zoo_configs/sac_with_model.yml" in names
    assert "sb3_uduc/py.typed" in names
    assert "sb3_uduc/envs/specs/task_spec.py" in names
    assert not any(n.startswith("tests/") for n in names)


def test_constraints_pin_versions_that_the_metadata_allows():
    # `make install` pins the physics / SB3 stack (constraints.txt) so that a study spanning sessions keeps its
    # numbers; every pin must lie inside setup.cfg's range, or a fresh install would fail to resolve.
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    ranges = {}
    for line in cfg["options"]["install_requires"].split("\n"):
        if line.strip():
            req = Requirement(line.strip())
            ranges[canonicalize_name(req.name)] = req.specifier
    pins = [
        Requirement(line.strip())
        for line in (REPO / "constraints.txt").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert {canonicalize_name(p.name) for p in pins} >= {"mujoco", "dm-control", "stable-baselines3", "numpy"}
    for pin in pins:
        (spec,) = pin.specifier
        assert spec.operator == "==", pin
        name = canonicalize_name(pin.name)
        if name in ranges:
            assert ranges[name].contains(spec.version), f"{pin} outside setup.cfg's {name}{ranges[name]}"
    assert "-c constraints.txt" in (REPO / "Makefile").read_text()
