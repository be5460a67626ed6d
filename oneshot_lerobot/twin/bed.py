"""The ball bed: initial placement above the source container, settling, and where each ball is.

Balls start on a jittered lattice inside the source container and are dropped; `settle` steps physics until
every ball is slower than the settle speed. Ball queries are vectorized over the contiguous free-joint block
so the ground truth costs microseconds per frame.
"""

from __future__ import annotations

import numpy as np

from .config import TwinConfig
from .scene import SceneIndex

FREE_QPOS = 7  # x y z qw qx qy qz
FREE_DOF = 6
LATTICE_GAP = 1.08  # lattice pitch in ball diameters: a little air so nothing starts in contact
LATTICE_JITTER = 0.03  # fraction of a diameter, breaks the lattice's symmetry
SETTLE_CHECK_INTERVAL = 0.1  # s of simulated time between speed checks
SETTLE_MAX_TIME = 6.0  # s, give up settling after this and say so


def ball_positions(index: SceneIndex, qpos: np.ndarray) -> np.ndarray:
    """(n, 3) ball centres in the world."""
    block = qpos[index.ball_qpos0 : index.ball_qpos0 + FREE_QPOS * index.n_balls]
    return block.reshape(index.n_balls, FREE_QPOS)[:, :3]


def ball_speeds(index: SceneIndex, qvel: np.ndarray) -> np.ndarray:
    """(n,) linear speed of each ball in m/s."""
    block = qvel[index.ball_dof0 : index.ball_dof0 + FREE_DOF * index.n_balls]
    return np.linalg.norm(block.reshape(index.n_balls, FREE_DOF)[:, :3], axis=1)


def place_bed(model, data, cfg: TwinConfig, index: SceneIndex, rng: np.random.Generator) -> None:
    """Put every ball on a jittered lattice inside the source container (at its current mocap pose)."""
    r = cfg.ball_radius
    pitch = 2.0 * r * LATTICE_GAP
    lx, ly, _ = cfg.source.inner_size
    nx = max(int((lx - 2 * r) // pitch) + 1, 1)
    ny = max(int((ly - 2 * r) // pitch) + 1, 1)
    centre = data.mocap_pos[index.source_mocap]
    x0 = centre[0] - (nx - 1) * pitch / 2.0
    y0 = centre[1] - (ny - 1) * pitch / 2.0
    order = rng.permutation(cfg.n_balls)  # which ball takes which lattice site: avoids id-correlated layers
    block = data.qpos[index.ball_qpos0 : index.ball_qpos0 + FREE_QPOS * index.n_balls].reshape(index.n_balls, FREE_QPOS)
    for site, ball in enumerate(order):
        layer, rest = divmod(site, nx * ny)
        iy, ix = divmod(rest, nx)
        jitter = rng.uniform(-LATTICE_JITTER, LATTICE_JITTER, 2) * 2 * r
        block[ball, 0] = x0 + ix * pitch + jitter[0]
        block[ball, 1] = y0 + iy * pitch + jitter[1]
        block[ball, 2] = centre[2] + r * 1.02 + layer * pitch
        block[ball, 3:] = (1.0, 0.0, 0.0, 0.0)
    data.qvel[index.ball_dof0 : index.ball_dof0 + FREE_DOF * index.n_balls] = 0.0


def settle(model, data, cfg: TwinConfig, index: SceneIndex, *, before_step=None) -> float:
    """Step until every ball is slower than `cfg.physics.settle_speed` and at least `settle_time` has passed.

    `before_step` (optional) is called before each step, e.g. to hold the arm still. Returns the settled time in s;
    raises RuntimeError if the bed does not settle within SETTLE_MAX_TIME (a sign of a broken scene).
    """
    import mujoco

    dt = model.opt.timestep
    check_every = max(int(round(SETTLE_CHECK_INTERVAL / dt)), 1)
    t = 0.0
    steps = 0
    while True:
        if before_step is not None:
            before_step()
        mujoco.mj_step(model, data)
        steps += 1
        t = steps * dt
        if steps % check_every:
            continue
        if t >= cfg.physics.settle_time and ball_speeds(index, data.qvel).max() < cfg.physics.settle_speed:
            return t
        if t >= SETTLE_MAX_TIME:
            raise RuntimeError(
                f"ball bed did not settle within {SETTLE_MAX_TIME} s (max speed "
                f"{ball_speeds(index, data.qvel).max():.3f} m/s): check ball count, radius and container size"
            )


def inside_box(points: np.ndarray, centre: np.ndarray, rotation: np.ndarray, half: np.ndarray, lo_z: float = 0.0) -> np.ndarray:
    """Boolean mask of points inside a box given in a frame (centre, 3x3 rotation): |x|,|y| <= half, lo_z <= z <= 2 half_z."""
    local = (points - centre) @ rotation
    return (np.abs(local[:, 0]) <= half[0]) & (np.abs(local[:, 1]) <= half[1]) & (local[:, 2] >= lo_z) & (local[:, 2] <= 2 * half[2])
