"""MuJoCo's OpenGL backend: chosen before ``mujoco`` is imported, failing in one line.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and picks
its OpenGL backend from it. :func:`select_backend` sets the default (``egl``:
headless, works on the CPU through Mesa's llvmpipe), honours a backend the
user chose (``osmesa`` included) and checks that its driver library can be
loaded at all. Where it cannot, importing ``mujoco`` would itself fail (PyOpenGL
raises while it loads), taking the physics down with it; so the backend is
switched off instead (``MUJOCO_GL=disable``), the reason is kept, and
:func:`make_renderer` raises :class:`RenderUnavailable` with it. The physics
never needs OpenGL.

If ``mujoco`` was imported before :func:`select_backend` runs, the backend it
chose then stands (nothing here can change it); a renderer that cannot start
then fails with :class:`RenderUnavailable` saying to set ``MUJOCO_GL`` first.

This module does not import ``mujoco`` at import time.
"""

from __future__ import annotations

import ctypes
import os
import sys
from typing import Any

DEFAULT_BACKEND = "egl"

# Shared libraries PyOpenGL loads for each headless backend: each group needs
# one loadable member.
_LIBRARIES: dict[str, tuple[tuple[str, ...], ...]] = {
    "egl": (
        ("libEGL.so.1", "libEGL.so"),
        ("libOpenGL.so.0", "libOpenGL.so", "libGL.so.1", "libGL.so", "libGLESv2.so.2"),
    ),
    "osmesa": (("libOSMesa.so", "libOSMesa.so.8", "libOSMesa.so.6"),),
}
_FIX = {
    "egl": "install Mesa's EGL (apt-get install libegl1 libgl1-mesa-dri) "
    "or set MUJOCO_GL=osmesa with libosmesa6 installed",
    "osmesa": "install OSMesa (apt-get install libosmesa6) "
    "or set MUJOCO_GL=egl with Mesa's EGL installed (libegl1 libgl1-mesa-dri)",
}
_DISPLAY = {"egl": "EGL", "osmesa": "OSMesa"}
# Values MuJoCo accepts on Linux (anything else makes ``import mujoco`` raise).
_KNOWN = {"", "enable", "enabled", "on", "true", "1", "glfw", "glx", "egl", "osmesa"}
_OFF = {"disable", "disabled", "off", "false", "0"}
_FIX_OTHER = (
    "set MUJOCO_GL=egl (Mesa's EGL: apt-get install libegl1 libgl1-mesa-dri) "
    "before mujoco is first imported"
)


class RenderUnavailable(RuntimeError):
    """No OpenGL context can be made; the message says why and how to fix it."""


_state: dict[str, str] = {"backend": "", "problem": ""}


def _loadable(names: tuple[str, ...]) -> bool:
    for name in names:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def select_backend() -> str:
    """Choose ``MUJOCO_GL`` before ``mujoco`` is first imported (idempotent).

    Sets ``MUJOCO_GL=egl`` unless the user set it; if the chosen backend's
    driver library cannot be loaded, sets ``MUJOCO_GL=disable`` so that
    ``mujoco`` (the physics) still imports, and remembers why for
    :func:`make_renderer`. Does nothing once ``mujoco`` is imported.

    Returns:
        The backend rendering will use, e.g. ``"egl"`` or ``"osmesa"``.
    """
    if _state["backend"]:
        return _state["backend"]
    if "mujoco" in sys.modules:
        _state["backend"] = os.environ.get("MUJOCO_GL", "").strip().lower() or "glfw"
        return _state["backend"]
    if not os.environ.get("MUJOCO_GL", "").strip():  # unset or empty: the default
        os.environ["MUJOCO_GL"] = DEFAULT_BACKEND
    backend = os.environ["MUJOCO_GL"].strip().lower()
    _state["backend"] = backend
    groups = _LIBRARIES.get(backend, ())
    if backend in _OFF:
        _state["problem"] = f"cannot render: MUJOCO_GL={backend} switches OpenGL off; {_FIX_OTHER}"
    elif backend not in _KNOWN:
        _state["problem"] = (
            f"cannot render: MUJOCO_GL={backend!r} is not a MuJoCo OpenGL backend "
            "(use egl, osmesa or glfw)"
        )
    elif not all(_loadable(group) for group in groups):
        missing = " and ".join(g[0] for g in groups if not _loadable(g))
        _state["problem"] = (
            f"cannot render: no {_DISPLAY[backend]} driver could be loaded "
            f"(MUJOCO_GL={backend}: {missing} not found); {_FIX[backend]}"
        )
    if _state["problem"]:
        os.environ["MUJOCO_GL"] = "disable"  # so that `import mujoco` (the physics) works
    return backend


def make_renderer(model: Any, *, width: int, height: int) -> Any:
    """A ``mujoco.Renderer`` for ``model``, or one clear error.

    Args:
        model: the ``mujoco.MjModel`` to draw.
        width: image width, pixels.
        height: image height, pixels.

    Returns:
        The renderer (close it when done).

    Raises:
        RenderUnavailable: no OpenGL context can be created; the message names
            the backend and how to fix it.
    """
    backend = select_backend()
    if _state["problem"]:
        raise RenderUnavailable(_state["problem"])
    import warnings

    import mujoco

    try:
        with warnings.catch_warnings():  # GLFW warns on stderr before it fails
            warnings.simplefilter("ignore")
            return mujoco.Renderer(model, height=height, width=width)
    except ValueError:
        raise  # a size beyond the offscreen buffer: a bug here, not the driver
    except Exception as exc:  # every backend fails its own way
        raise RenderUnavailable(
            f"cannot render: no OpenGL context could be created with MUJOCO_GL={backend} "
            f"({_first_sentence(exc)}); {_FIX.get(backend, _FIX_OTHER)}"
        ) from None


def _first_sentence(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text.split(". ")[0].rstrip(".")[:200]
