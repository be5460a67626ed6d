"""The MuJoCo twin of the scooping cell: scene, physics, sensors, camera, demonstrator, gymnasium env.

MuJoCo picks its OpenGL backend when it is first imported; headless CPUs need EGL (Mesa) or OSMesa, so the
default is set here, before anything below imports mujoco. A user's own MUJOCO_GL wins.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
