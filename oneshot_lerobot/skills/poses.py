"""Pose algebra the skills need, on plain numpy (the hot path runs at 30 Hz per env and must stay well under 1 ms).

Conventions: positions in m, world frame; quaternions (w, x, y, z) as the twin's action and state carry them.
Demonstration trajectories in a skill sequence are stored (x, y, z, qx, qy, qz, qw) as ROS and the dataset write
them; `from_xyzw` converts.
"""

from __future__ import annotations

import math

import numpy as np

from ..twin.control import quat_conj, quat_from_rotvec, quat_mul  # noqa: F401  (w x y z, plain numpy)
from ..twin.demonstrator import min_jerk  # noqa: F401  (the same profile the demonstrator moves along)

SMOOTHING_WINDOW = 9  # frames (0.3 s at 30 Hz): Savitzky-Golay window over a demonstrated trajectory
SMOOTHING_ORDER = 2  # polynomial order: keeps the shape of a 0.5 s motion, removes tremor and tracking noise


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of q, the short way round."""
    if q[0] < 0:
        q = -q
    s = math.sqrt(float(q[1:] @ q[1:]))
    if s < 1e-12:
        return np.zeros(3)
    angle = 2.0 * math.atan2(s, q[0])
    return q[1:] * (angle / s)


def rotation_error(q_target: np.ndarray, q_current: np.ndarray) -> np.ndarray:
    """World-frame rotation vector taking q_current onto q_target."""
    return rotvec_from_quat(quat_mul(q_target, quat_conj(q_current)))


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])


def yaw_of(q: np.ndarray) -> float:
    """Heading (rad) of a frame's x axis in the world's x-y plane."""
    m = quat_to_matrix(q)
    return math.atan2(m[1, 0], m[0, 0])


def from_xyzw(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 7) x y z qx qy qz qw -> positions (n, 3) and quaternions (n, 4) w x y z, sign-continuous."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    quats = poses[:, [6, 3, 4, 5]].copy()
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    for i in range(1, len(quats)):
        if quats[i] @ quats[i - 1] < 0:
            quats[i] = -quats[i]
    return poses[:, :3].copy(), quats


def smooth_trajectory(pos: np.ndarray, quats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Savitzky-Golay smoothing of a demonstrated path: the robot should follow the motion, not the tremor of the
    hand or the frame-to-frame noise of the tracker. Segments shorter than the window are returned unchanged."""
    n = len(pos)
    window = min(SMOOTHING_WINDOW, n if n % 2 else n - 1)
    if window <= SMOOTHING_ORDER + 1:
        return pos, quats
    from scipy.signal import savgol_filter  # imported when the runtime is built (SkillRuntime), not mid-episode

    p = savgol_filter(pos, window, SMOOTHING_ORDER, axis=0, mode="interp")
    q = savgol_filter(quats, window, SMOOTHING_ORDER, axis=0, mode="interp")
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    # keep the exact end points: a skill's goal is where the demonstration ended
    p[0], p[-1], q[0], q[-1] = pos[0], pos[-1], quats[0], quats[-1]
    return p, q


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(d)
    return (math.sin((1 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)


def sample(pos: np.ndarray, quats: np.ndarray, u: float) -> tuple[np.ndarray, np.ndarray]:
    """Pose at fractional index u of a sampled trajectory (clamped to its ends), linear / slerp in between."""
    n = len(pos)
    if u <= 0 or n == 1:
        return pos[0].copy(), quats[0].copy()
    if u >= n - 1:
        return pos[-1].copy(), quats[-1].copy()
    i = int(u)
    s = u - i
    return pos[i] + s * (pos[i + 1] - pos[i]), slerp(quats[i], quats[i + 1], s)
