"""Payload from the wrist F/T sensor, compensated for the tool's own weight, at a static hold."""

import numpy as np
import pytest

from oneshot_lerobot.geometry import yaw_pitch_quat
from oneshot_lerobot.twin.payload import PayloadEstimator
from oneshot_lerobot.twin.robot import ArmDriver
from oneshot_lerobot.twin.sim import TwinSim
from tests.conftest import small_config

SETTLE_TIME = 1.0  # s for the balls in the scoop to come to rest
AVERAGE_TIME = 0.3  # s of F/T readings averaged, as one would on the real sensor


def _hold_with_balls(n_in_scoop: int, pitch: float):
    import mujoco

    cfg = small_config(operator="robot", n_balls=max(n_in_scoop, 1))
    sim = TwinSim(cfg)
    arm = ArmDriver(sim)
    pos, quat = np.array([0.0, -0.05, 0.18]), yaw_pitch_quat(0.0, pitch)
    arm.plan_start(pos, quat)
    mujoco.mj_resetData(sim.model, sim.data)
    arm.hold(initial=True)
    mujoco.mj_forward(sim.model, sim.data)
    estimator = PayloadEstimator.for_sim(sim)
    # balls on a grid on the bowl's floor (or, with none wanted, parked on the table far away)
    tcp, rot = sim.data.site_xpos[sim.index.tcp_site].copy(), sim.data.site_xmat[sim.index.tcp_site].reshape(3, 3)
    r = cfg.ball_radius
    block = sim.data.qpos[sim.index.ball_qpos0 : sim.index.ball_qpos0 + 7 * cfg.n_balls].reshape(cfg.n_balls, 7)
    grid = [(x, y) for x in np.linspace(-0.022, 0.022, 4) for y in np.linspace(-0.018, 0.018, 3)]
    for i in range(cfg.n_balls):
        if i < n_in_scoop:
            layer, cell = divmod(i, len(grid))
            local = np.array([grid[cell][0], grid[cell][1], r * 1.05 + layer * 2.1 * r])
            block[i, :3] = tcp + rot @ local
        else:
            block[i, :3] = (0.4, 0.4 - 0.02 * i, r)
        block[i, 3:] = (1, 0, 0, 0)
    arm.command(pos, quat)
    readings = []
    steps = int((SETTLE_TIME + AVERAGE_TIME) / sim.dt)
    for k in range(steps):
        arm.physics_step()
        mujoco.mj_step(sim.model, sim.data)
        if k * sim.dt >= SETTLE_TIME:
            readings.append(sim.wrench())
    wrench = np.mean(readings, axis=0)
    return sim, estimator, wrench


@pytest.mark.parametrize("n_balls, pitch", [(0, 0.0), (12, -0.12), (20, -0.2), (8, -0.08)])  # held nose-up, as a person carries a loaded scoop
def test_payload_estimate_within_5_percent_or_2_g(n_balls, pitch):
    sim, estimator, wrench = _hold_with_balls(n_balls, pitch)
    truth = sim.masses().scoop
    estimate = estimator.mass(wrench, sim.ft_rotation())
    tolerance = max(0.05 * truth, 0.002)
    assert abs(estimate - truth) <= tolerance, f"estimate {estimate * 1000:.1f} g vs truth {truth * 1000:.1f} g"
    if n_balls:
        assert truth == pytest.approx(n_balls * sim.cfg.ball_mass)  # every placed ball stayed in the scoop


def test_uncompensated_reading_would_be_wrong():
    """The tool's weight matters: without compensation the same reading overstates the payload by the tool."""
    sim, estimator, wrench = _hold_with_balls(12, -0.12)
    raw = float(sim.ft_rotation() @ wrench[:3] @ np.array([0, 0, 1.0])) / 9.81
    assert raw - sim.masses().scoop == pytest.approx(estimator.tool_mass, rel=0.05)
