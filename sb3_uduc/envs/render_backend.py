"""The OpenGL backend of dm_control's renderer on a headless machine (:func:`select_render_backend`)."""

from __future__ import annotations

import importlib
import os
import sys

__all__ = ["RENDER_BACKEND_NOTE", "select_render_backend"]

#: Why :func:`select_render_backend` chose its backend (``None``: it did not choose one), for error messages.
RENDER_BACKEND_NOTE: str | None = None


def select_render_backend() -> str | None:
    """Choose dm_control's OpenGL backend on a headless Linux machine before dm_control is first imported.

    Does nothing when ``MUJOCO_GL`` is set (also to ``""``), when dm_control's renderer is already imported,
    when ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set, or on macOS/Windows. Otherwise it sets ``MUJOCO_GL`` (in
    ``os.environ``, so subprocesses inherit it) to the first of ``egl`` (tried by importing dm_control's
    renderer, which initialises an EGL display) and ``osmesa`` (if libOSMesa is installed) that works, else
    to ``disabled``. Called by :mod:`sb3_uduc.envs.dmc` before it imports dm_control, so dm_control never
    tries GLFW (and never prints GLFW's ``DISPLAY`` warning) where there is no display.

    :return: the backend chosen here (``"egl"``, ``"osmesa"`` or ``"disabled"``), or ``None`` when it left
        the choice to the user / dm_control
    """
    global RENDER_BACKEND_NOTE
    if "MUJOCO_GL" in os.environ or "dm_control._render" in sys.modules:
        return None
    if not sys.platform.startswith("linux") or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return None
    pyopengl = os.environ.get("PYOPENGL_PLATFORM")
    tried: list[str] = []
    for backend in ("egl", "osmesa"):
        if pyopengl and pyopengl != backend:
            continue  # dm_control refuses a backend that differs from PYOPENGL_PLATFORM
        if backend == "osmesa":
            import ctypes.util

            if ctypes.util.find_library("OSMesa") is None:
                tried.append("osmesa (libOSMesa not installed)")
                continue
        os.environ["MUJOCO_GL"] = backend
        try:
            importlib.import_module("dm_control._render")
        # ImportError("Cannot initialize a headless EGL display."), RuntimeError (bad MUJOCO_EGL_DEVICE_ID), ...
        except Exception as exc:
            tried.append(f"{backend} ({type(exc).__name__}: {exc})")
            sys.modules.pop("dm_control._render", None)
            del os.environ["MUJOCO_GL"]
            if pyopengl is None:
                os.environ.pop("PYOPENGL_PLATFORM", None)
            else:
                os.environ["PYOPENGL_PLATFORM"] = pyopengl
            if "OpenGL" in sys.modules:
                break  # PyOpenGL fixed its platform when it was imported: no second backend in this process
            continue
        RENDER_BACKEND_NOTE = f"no DISPLAY, so sb3_uduc set MUJOCO_GL={backend}"
        return backend
    os.environ["MUJOCO_GL"] = "disabled"
    RENDER_BACKEND_NOTE = (
        "no DISPLAY and no headless OpenGL backend works here (tried: "
        + ("; ".join(tried) if tried else f"none, PYOPENGL_PLATFORM={pyopengl!r}")
        + "), so sb3_uduc set MUJOCO_GL=disabled"
    )
    return "disabled"
