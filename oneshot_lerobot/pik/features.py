"""Contact features from tracked geometry (paper section III-A, eq. 1).

Per frame, from the tool's pose and the objects' poses (world frame, [x y z qx qy qz qw]) and the object database:
- phi: contact between the hand and the hand-nearest object. The demonstrator's hand holds the tool throughout a
  scooping demo; a tool is taken to be in the hand while it is tracked off its resting place (above the table).
- psi: contact between the object in hand (the tool) and the object nearest to it: the tool's tool-centre point is
  inside a container's inner volume (below its rim), i.e. in the container's media.
- nearest: index of the container the tool is nearest to (horizontal distance to its inner footprint).
- over: index of the container whose footprint the tool is above (-1 if none).
- X: the tool's pose relative to each container; Y: the tool's absolute velocity.
- u(dX), u(dY) of eq. 1: unit steps of the change in distance to the reference object and of the vertical velocity.
- tilt: the tool's pitch (rad, nose-down positive), from which the tool's state (filled / empty) follows.
Frames where the tool's pose is missing (NaN: perception lost it) are bridged for the kinematic signals by linear
interpolation of position and slerp of orientation between the valid frames around them (held at the ends); the
`valid` mask keeps which frames were seen, and segment summaries count only those. Object poses are held.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

TABLE_CLEARANCE = 0.02  # m: a tool whose TCP is higher than this above the table is off its resting place
RIM_MARGIN = 0.005  # m: TCP this far below the rim counts as inside the container
FOOTPRINT_MARGIN = 0.01  # m around a container's inner footprint
SPEED_SMOOTHING_S = 0.1  # s, centred window for velocities
ANGULAR_LEVER = 0.1  # m: rad/s are weighted as the speed of a point this far from the TCP


@dataclass(frozen=True)
class ContainerGeometry:
    """What contact detection needs of a container: inner size (m) with the frame at the inner floor centre."""

    name: str
    inner_size: tuple[float, float, float]


@dataclass
class FrameFeatures:
    fps: float
    container_names: tuple[str, ...]
    phi: np.ndarray  # (N,) 0/1
    psi: np.ndarray  # (N,) 0/1
    contact_object: np.ndarray  # (N,) container index in contact, -1 none
    over: np.ndarray  # (N,) container index the TCP is above (inside its footprint), -1 none
    nearest: np.ndarray  # (N,) container index nearest to the TCP
    distance: np.ndarray  # (N, n_containers) horizontal distance TCP -> inner footprint (0 inside), m
    relative: np.ndarray  # (N, n_containers, 7) TCP pose in each container's frame
    velocity: np.ndarray  # (N, 3) TCP linear velocity, world, m/s
    angular_speed: np.ndarray  # (N,) rad/s
    speed: np.ndarray  # (N,) combined speed, m/s (linear + ANGULAR_LEVER * angular)
    tilt: np.ndarray  # (N,) nose-down pitch of the tool, rad
    u_dy: np.ndarray  # (N,) 1 where the tool moves up
    valid: np.ndarray  # (N,) the tool's pose was measured (not bridged) on this frame

    @property
    def n(self) -> int:
        return len(self.phi)


def _fill_invalid(poses: np.ndarray) -> np.ndarray:
    """Zero-order hold over NaN rows (leading NaNs take the first valid row)."""
    out = poses.copy()
    valid = np.isfinite(out).all(axis=1)
    if not valid.any():
        raise ValueError("no valid pose in the whole episode")
    first = int(np.argmax(valid))
    out[:first] = out[first]
    for i in range(first + 1, len(out)):
        if not valid[i]:
            out[i] = out[i - 1]
    return out


def _bridge_invalid(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(poses with NaN rows bridged by interpolation between valid rows, valid mask)."""
    from scipy.spatial.transform import Slerp

    valid = np.isfinite(poses).all(axis=1)
    if valid.all():
        return poses.copy(), valid
    if valid.sum() < 2:
        return _fill_invalid(poses), valid
    idx = np.flatnonzero(valid)
    t = np.arange(len(poses))
    tc = np.clip(t, idx[0], idx[-1])
    out = np.empty_like(poses)
    for c in range(3):
        out[:, c] = np.interp(tc, idx, poses[idx, c])
    out[:, 3:] = Slerp(idx, Rotation.from_quat(poses[idx, 3:]))(tc).as_quat()
    return out, valid


def _smooth(x: np.ndarray, window: int) -> np.ndarray:
    if window <= 1:
        return x
    kernel = np.ones(window) / window
    pad = window // 2
    padded = np.pad(x, [(pad, window - 1 - pad)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    return np.apply_along_axis(lambda c: np.convolve(c, kernel, mode="valid"), 0, padded)


def tool_tilt(quat_xyzw: np.ndarray) -> np.ndarray:
    """Nose-down pitch (rad) of a tool frame whose x points to its lip: angle of x below the horizontal."""
    x_axis = Rotation.from_quat(quat_xyzw).apply([1.0, 0.0, 0.0])
    return np.arcsin(np.clip(-x_axis[:, 2], -1.0, 1.0))


def compute_features(tool: np.ndarray, containers: dict[str, np.ndarray], geometry: dict[str, ContainerGeometry],
                     fps: float) -> FrameFeatures:
    """Features for every frame. `tool` (N,7) is the TCP pose; `containers` maps names to (N,7) poses."""
    tool, valid = _bridge_invalid(np.asarray(tool, dtype=float))
    names = tuple(containers)
    n = len(tool)
    tcp = tool[:, :3]
    rel = np.zeros((n, len(names), 7))
    dist = np.zeros((n, len(names)))
    inside = np.zeros((n, len(names)), dtype=bool)
    above = np.zeros((n, len(names)), dtype=bool)
    for j, name in enumerate(names):
        pose = _fill_invalid(np.asarray(containers[name], dtype=float))
        rot = Rotation.from_quat(pose[:, 3:])
        local = rot.inv().apply(tcp - pose[:, :3])
        local_rot = (rot.inv() * Rotation.from_quat(tool[:, 3:])).as_quat()
        rel[:, j, :3], rel[:, j, 3:] = local, local_rot
        lx, ly, lz = geometry[name].inner_size
        dx = np.maximum(np.abs(local[:, 0]) - lx / 2, 0.0)
        dy = np.maximum(np.abs(local[:, 1]) - ly / 2, 0.0)
        dist[:, j] = np.hypot(dx, dy)
        in_footprint = (np.abs(local[:, 0]) <= lx / 2 + FOOTPRINT_MARGIN) & (np.abs(local[:, 1]) <= ly / 2 + FOOTPRINT_MARGIN)
        above[:, j] = in_footprint
        inside[:, j] = in_footprint & (local[:, 2] <= lz - RIM_MARGIN)
    psi = inside.any(axis=1).astype(np.int64)
    contact = np.where(psi == 1, np.argmax(inside, axis=1), -1)
    over = np.where(above.any(axis=1), np.argmax(above, axis=1), -1)
    nearest = np.argmin(dist, axis=1)
    window = max(int(round(SPEED_SMOOTHING_S * fps)), 1)
    pos = _smooth(tcp, window)
    vel = np.gradient(pos, 1.0 / fps, axis=0)
    rots = Rotation.from_quat(tool[:, 3:])
    ang = np.zeros(n)
    if n > 1:
        step = (rots[1:] * rots[:-1].inv()).magnitude() * fps
        ang[1:] = step
        ang[0] = step[0]
    ang = _smooth(ang[:, None], window)[:, 0]
    speed = np.linalg.norm(vel, axis=1) + ANGULAR_LEVER * ang
    phi = (tcp[:, 2] > TABLE_CLEARANCE).astype(np.int64)
    return FrameFeatures(
        fps=fps, container_names=names, phi=phi, psi=psi, contact_object=contact, over=over, nearest=nearest,
        distance=dist, relative=rel, velocity=vel, angular_speed=ang, speed=speed, tilt=tool_tilt(tool[:, 3:]),
        u_dy=(vel[:, 2] > 0).astype(np.int64), valid=valid,
    )
