"""Headless rendering backend: no GLFW/DISPLAY warning without a display, rendering kept.

Each case runs in a fresh interpreter, because dm_control picks its OpenGL backend once, on first import.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="the headless backend is Linux-only"
)

SCRIPT = """
import os
import sb3_uduc, gymnasium as gym
from sb3_uduc.envs.dmc import RenderError
env = gym.make("UDUC/WalkerStand-v0", render_mode="rgb_array")
env.reset(seed=0)
env.step(env.action_space.sample())
print("MUJOCO_GL=" + str(os.environ.get("MUJOCO_GL")))
try:
    frame = env.render()
    print("FRAME", frame.shape, frame.dtype, bool(frame.std() > 0))
except RenderError as exc:
    print("RENDER_ERROR", exc)
env.close()
"""


def _run(extra_env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    env.pop("PYOPENGL_PLATFORM", None)
    env.update({"OMP_NUM_THREADS": "1", **(extra_env or {})})
    return subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300, check=False
    )


def _assert_no_display_warning(stderr: str) -> None:
    assert "GLFW" not in stderr and "DISPLAY" not in stderr, stderr


def test_no_glfw_warning_without_display_and_rendering_still_works():
    result = _run()
    assert result.returncode == 0, result.stderr
    _assert_no_display_warning(result.stderr)
    backend = result.stdout.split("MUJOCO_GL=")[1].split()[0]
    assert backend in ("egl", "osmesa", "disabled")
    if backend == "disabled":  # no headless OpenGL here: a clear error instead of an image
        assert "RENDER_ERROR" in result.stdout and "MUJOCO_GL=egl" in result.stdout
    else:
        assert "FRAME (240, 320, 3) uint8 True" in result.stdout, result.stdout


def test_a_failing_egl_falls_back_to_a_clear_render_error():
    # an impossible EGL device makes dm_control's EGL backend fail on import
    result = _run({"MUJOCO_EGL_DEVICE_ID": "99"})
    assert result.returncode == 0, result.stderr
    _assert_no_display_warning(result.stderr)
    assert "MUJOCO_GL=disabled" in result.stdout
    assert "RENDER_ERROR" in result.stdout and "no headless OpenGL backend works here" in result.stdout


def test_a_user_choice_of_mujoco_gl_is_kept():
    result = _run({"MUJOCO_GL": "disabled"})
    assert result.returncode == 0, result.stderr
    assert "MUJOCO_GL=disabled" in result.stdout
    assert "RENDER_ERROR" in result.stdout and "MUJOCO_GL='disabled'" in result.stdout


def test_importing_the_package_does_not_import_dm_control():
    code = "import sys, sb3_uduc, os; print('dm_control' in sys.modules, os.environ.get('MUJOCO_GL'))"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "None"]  # the backend is chosen only when an env is built
    _assert_no_display_warning(out.stderr)
