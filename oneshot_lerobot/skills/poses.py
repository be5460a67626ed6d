"""Trajectory helpers of the skills: smoothing a demonstrated path and sampling it in time, on plain numpy (the
hot path runs at 30 Hz per env and must stay well under 1 ms).

Rotations and the pose conventions are `oneshot_lerobot.geometry`'s (quaternions w x y z inside; demonstration
trajectories stored x y z qx qy qz qw, converted with `geometry.pose_from_xyzw`): the robot side has one quaternion
library, and it is not the twin's.
"""

from __future__ import annotations

import numpy as np

from ..geometry import slerp

SMOOTHING_WINDOW = 9  # frames (0.3 s at 30 Hz): Savitzky-Golay window over a demonstrated trajectory
SMOOTHING_ORDER = 2  # polynomial order: keeps the shape of a 0.5 s motion, removes tremor and tracking noise


def smooth_trajectory(pos: np.ndarray, quats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Savitzky-Golay smoothing of a demonstrated path: the robot should follow the motion, not the tremor of the
    hand or the frame-to-frame noise of the tracker. Segments shorter than the window are returned unchanged."""
    n = len(pos)
    window = min(SMOOTHING_WINDOW, n if n % 2 else n - 1)
    if window <= SMOOTHING_ORDER + 1:
        return pos, quats
    from scipy.signal import (
        savgol_filter,  # imported when the runtime is built (SkillRuntime), not mid-episode
    )

    p = savgol_filter(pos, window, SMOOTHING_ORDER, axis=0, mode="interp")
    q = savgol_filter(quats, window, SMOOTHING_ORDER, axis=0, mode="interp")
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    # keep the exact end points: a skill's goal is where the demonstration ended
    p[0], p[-1], q[0], q[-1] = pos[0], pos[-1], quats[0], quats[-1]
    return p, q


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
