"""Off-screen rendering on a headless CPU: say in one line why MuJoCo's GL backend cannot start, and how to fix it.

MuJoCo chooses its OpenGL backend once, when `mujoco` is first imported, from the `MUJOCO_GL` environment variable
(unset: GLFW, which needs a display). Nothing in this package sets it on import (a library must not change the
process's environment): the `oneshot` CLI sets `MUJOCO_GL=egl` before it imports MuJoCo, and any other program that
renders the twin on a headless machine must set it before its first `import mujoco` (`MUJOCO_GL=egl python ...`).
Setting it later has no effect, which is why the error says "before".
"""

from __future__ import annotations

import os
import sys

from ..errors import OneShotError

SUPPORTED_BACKENDS = ("egl", "osmesa", "glfw")
HEADLESS_BACKENDS = ("egl", "osmesa")
FIX = ("set MUJOCO_GL=egl (Mesa's EGL: libegl1, libgl1-mesa-dri) or MUJOCO_GL=osmesa (libosmesa6) before Python "
       "first imports mujoco, e.g. `MUJOCO_GL=egl python ...`; MuJoCo reads it only at import")


class RenderingUnavailable(OneShotError, RuntimeError):
    """No OpenGL backend could start; the message says what to set or install."""


def gl_backend() -> str:
    """The backend MuJoCo chose at import ("" when MUJOCO_GL was unset: GLFW), read without importing a backend."""
    try:
        from mujoco.rendering.classic import gl_context

        chosen = getattr(gl_context, "_MUJOCO_GL", None)  # what MuJoCo read at its import
    except ImportError:  # pragma: no cover - other MuJoCo layouts
        chosen = None
    return (chosen if chosen is not None else os.environ.get("MUJOCO_GL", "")).lower().strip()


def ensure_gl_backend() -> str:
    """The backend in use; raises RenderingUnavailable (one line, the fix) when it cannot work here."""
    import mujoco  # noqa: F401  (the import is what selects the backend)

    backend = gl_backend()
    shown = backend or "unset (GLFW)"
    if backend and backend not in SUPPORTED_BACKENDS:
        raise RenderingUnavailable(f"MUJOCO_GL={backend!r}: use one of {', '.join(SUPPORTED_BACKENDS)}; {FIX}")
    headless = sys.platform.startswith("linux") and not os.environ.get("DISPLAY") and \
        not os.environ.get("WAYLAND_DISPLAY")
    if backend not in HEADLESS_BACKENDS and headless:
        raise RenderingUnavailable(f"MUJOCO_GL is {shown} and there is no display to open a GLFW window on: {FIX}")
    return backend or "glfw"


def make_renderer(model, height: int, width: int):
    """`mujoco.Renderer(model, height, width)`, or RenderingUnavailable naming the backend and the fix."""
    import mujoco

    backend = ensure_gl_backend()
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # pragma: no cover - depends on the machine's GL libraries
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RenderingUnavailable(f"MuJoCo cannot start OpenGL backend {backend!r} ({first}): {FIX}") from None
