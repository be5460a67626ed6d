"""The MuJoCo twin of the scooping cell: scene, physics, sensors, camera, demonstrator, gymnasium env, and the
object database it writes for the robot's perception (`object_database`).

Importing the twin sets no environment variable. MuJoCo picks its OpenGL backend once, when `mujoco` is first
imported, from `MUJOCO_GL`: a headless machine needs `MUJOCO_GL=egl` (Mesa) or `osmesa` set *before* that import.
The `oneshot` CLI and the tests set it; a program of your own that renders the twin must too (`twin.rendering`
says so in one line when the backend it finds cannot start).
"""
