"""Off-screen rendering on a headless CPU: make sure MuJoCo's GL backend can start, with one clear error if not."""

from __future__ import annotations

from ..errors import OneShotError

import os

SUPPORTED_BACKENDS = ("egl", "osmesa", "glfw")


class RenderingUnavailable(OneShotError, RuntimeError):
    """No OpenGL backend could start; the message says which packages to install."""


def ensure_gl_backend() -> str:
    """The backend in use; raises RenderingUnavailable with a fix if MUJOCO_GL names none that can start."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend not in SUPPORTED_BACKENDS:
        raise RenderingUnavailable(f"MUJOCO_GL={backend!r}: use one of {', '.join(SUPPORTED_BACKENDS)}")
    try:
        import mujoco  # noqa: F401  (import selects the backend)
        from mujoco import gl_context  # noqa: F401
    except Exception as exc:  # pragma: no cover - depends on the machine's GL libraries
        raise RenderingUnavailable(
            f"MuJoCo cannot start OpenGL backend {backend!r} ({exc}); install Mesa's EGL (libegl1, libgl1-mesa-dri) "
            "or set MUJOCO_GL=osmesa with libosmesa6"
        ) from exc
    return backend
