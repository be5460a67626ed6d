"""The least-resistance path: bounds, boundary conditions, filling, and less predicted work than a steep demo."""

from __future__ import annotations

import numpy as np

from oneshot_lerobot.geometry import yaw_pitch_quat
from oneshot_lerobot.perception.objects import load_objects
from oneshot_lerobot.resources import TWIN_OBJECTS
from oneshot_lerobot.rft.model import ZhangLaw, scoop_dimensions, scoop_model
from oneshot_lerobot.rft.path import (
    FEASIBILITY_TOLERANCE,
    apply_offsets,
    least_resistance_path,
    pitch_of,
    plot_pitch_profiles,
)
from oneshot_lerobot.skills.spec import SCOOP_OFFSET_LIMIT, SCOOP_WAYPOINTS

DIMS = scoop_dimensions(load_objects(TWIN_OBJECTS))
SURFACE = 0.03


def steep_demo(n: int = 16):
    """A dip through the bed, entered nose down at 0.55 rad (the demonstrator's steep entry) and left nose up."""
    s = np.linspace(0.0, 1.0, n)
    positions = np.c_[-0.04 + 0.08 * s, np.zeros(n), SURFACE + 0.012 - 0.025 * np.sin(np.pi * s)]
    quats = np.stack([yaw_pitch_quat(0.0, p) for p in 0.55 - 0.85 * s])
    return positions, quats


def test_pitch_of_and_offsets():
    quats = np.stack([yaw_pitch_quat(0.3, p) for p in (0.0, 0.2, 0.5)])
    assert np.allclose(pitch_of(quats), [0.0, 0.2, 0.5])
    pitched = apply_offsets(quats, [0.1, 0.1])
    assert np.allclose(pitch_of(pitched), [0.1, 0.3, 0.6])


def test_least_resistance_path_lowers_work_within_bounds_and_keeps_the_ends(tmp_path):
    model = scoop_model(DIMS, ZhangLaw(k=2.3, C=1.3, tan_gamma0=0.27), cell=0.008)
    positions, quats = steep_demo()
    result = least_resistance_path(model, positions, quats, SURFACE)
    offsets = np.asarray(result.offsets)
    assert len(offsets) == SCOOP_WAYPOINTS
    assert np.all(np.abs(offsets) <= SCOOP_OFFSET_LIMIT + 1e-12)
    assert offsets[0] == 0.0 and offsets[-1] == 0.0  # the demonstrated entry and exit poses
    tuned = apply_offsets(quats, offsets)
    assert np.allclose(tuned[0], quats[0]) and np.allclose(tuned[-1], quats[-1])
    assert result.success
    assert result.work_rft_j < result.work_demo_j  # less predicted resistance than the demonstration
    assert result.retained_rft_m3 >= result.retained_demo_m3 * (1 - FEASIBILITY_TOLERANCE) - 1e-12  # still fills
    out = plot_pitch_profiles(positions, quats, tmp_path / "pitch.png", profiles={"RFT path": result.offsets},
                              model=model, surface=SURFACE)
    assert out.stat().st_size > 1000


def test_fill_constraint_binds():
    """Asking for more filling than any pitch gives keeps the demonstration (nothing feasible beats it)."""
    model = scoop_model(DIMS, ZhangLaw(), cell=0.008)
    positions, quats = steep_demo()
    result = least_resistance_path(model, positions, quats, SURFACE, fill_ratio=5.0)
    assert result.offsets == (0.0,) * SCOOP_WAYPOINTS
    assert result.work_rft_j == result.work_demo_j
