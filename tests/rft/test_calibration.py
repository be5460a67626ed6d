"""Calibration: the fit recovers known constants from synthetic drags, the artefact round-trips, and one real drag
through a tiny twin bed reads a positive drag force."""

from __future__ import annotations

import json

import numpy as np
import pytest

from oneshot_lerobot.geometry import yaw_pitch_quat
from oneshot_lerobot.perception.objects import load_objects
from oneshot_lerobot.resources import TWIN_OBJECTS
from oneshot_lerobot.rft.calibration import (
    CalibrationError,
    DragRun,
    RFTCalibration,
    drag,
    fit_calibration,
    fit_law,
)
from oneshot_lerobot.rft.model import (
    LI2013,
    ZHANG2014,
    LiLaw,
    RFTModel,
    ZhangLaw,
    scoop_dimensions,
    scoop_plates,
)

DB = load_objects(TWIN_OBJECTS)
DIMS = scoop_dimensions(DB)
SURFACE = 0.025
PLATES = scoop_plates(DIMS, cell=0.008)  # coarser cells keep the fits quick


def synthetic_runs(law, offset: float, noise: float = 0.0) -> list[DragRun]:
    """Drags whose forces a known law produced (the bed's surface `offset` above the measured one)."""
    model = RFTModel(PLATES, law)
    rng = np.random.default_rng(0)
    runs = []
    for pitch in (-0.1, 0.15, 0.4, 0.65):
        quat = yaw_pitch_quat(0.0, pitch)
        for depth in (0.005, 0.012):
            z = SURFACE - depth + model.lowest_point(quat)
            positions = np.c_[np.linspace(-0.02, 0.02, 6), np.zeros(6), np.full(6, z)]
            quats = np.tile(quat, (6, 1))
            forces, _ = model.wrench(positions, quats, np.tile([1.0, 0, 0], (6, 1)), SURFACE + offset)
            forces = forces * (1.0 + noise * rng.standard_normal())
            runs.append(DragRun(pitch, depth, SURFACE, (1.0, 0.0, 0.0), positions, quats, forces))
    return runs


def test_fit_recovers_li_zeta_and_surface_offset():
    fit = fit_law(PLATES, synthetic_runs(LiLaw(zeta=0.8), offset=0.003), LI2013)
    assert fit["params"]["zeta"] == pytest.approx(0.8, rel=1e-3)
    assert fit["surface_offset_m"] == pytest.approx(0.003, abs=1e-5)
    assert fit["quality"]["r2"] > 0.9999


def test_fit_recovers_zhang_constants():
    truth = ZhangLaw(k=1.7, C=0.8, tan_gamma0=0.5)
    fit = fit_law(PLATES, synthetic_runs(truth, offset=0.0), ZHANG2014)
    assert fit["quality"]["median_relative_error"] < 1e-3
    assert fit["params"]["k"] == pytest.approx(1.7, rel=0.05)
    assert fit["params"]["C"] == pytest.approx(0.8, rel=0.1)
    assert fit["params"]["tan_gamma0"] == pytest.approx(0.5, rel=0.1)


def test_calibration_artefact_round_trips(tmp_path):
    runs = synthetic_runs(LiLaw(zeta=0.5), offset=0.0, noise=0.1)
    cal = fit_calibration(DIMS, runs, laws=(LI2013,), procedure={"note": "synthetic"})
    path = cal.save(tmp_path / "rft_calibration.json")
    back = RFTCalibration.load(path)
    assert back.preferred == LI2013 and back.laws == json.loads(json.dumps(cal.laws))
    assert [r.mean_drag for r in back.runs] == pytest.approx([r.mean_drag for r in runs], rel=1e-4)
    assert back.law().zeta == pytest.approx(cal.laws[LI2013]["params"]["zeta"])
    with pytest.raises(FileExistsError):
        cal.save(path)
    path.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(CalibrationError, match="not an RFT calibration"):
        RFTCalibration.load(path)


def test_one_real_drag_through_a_tiny_twin_bed():
    from oneshot_lerobot.twin.config import TwinConfig, source_bed_site
    from oneshot_lerobot.twin.env import make_env

    cfg = TwinConfig(n_balls=90)
    env = make_env(cfg, obs_type="state", render_mode=None, max_episode_steps=100_000)
    try:
        site = source_bed_site(cfg, DB["source"].dimensions,
                               surface_z=cfg.source.wall + 2 * cfg.ball_radius)  # one layer of balls
        run = drag(env, site, RFTModel(PLATES, LiLaw()), pitch=0.3, depth=0.006, seed=1)
    finally:
        env.close()
    assert len(run.positions) > 5
    assert run.mean_drag > 0.05  # N: the bed holds the scoop back
    assert np.all(np.abs(run.positions[:, 1] - cfg.source.position[1]) < 0.01)  # a straight drag


def test_the_shipped_default_loads_and_predicts():
    from oneshot_lerobot.rft.calibration import default_calibration

    cal = default_calibration()
    assert cal.preferred in cal.laws and cal.runs
    model = cal.model()
    run = cal.runs[0]
    from oneshot_lerobot.rft.calibration import predicted_drag

    assert predicted_drag(model, run, cal.surface_offset()) > 0
