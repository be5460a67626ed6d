"""Physics that holds: the bed settles, nothing tunnels during a scoop, no NaN, same seed same result."""

import numpy as np
import pytest

from oneshot_lerobot.twin.demonstrator import make_demo_plan
from oneshot_lerobot.twin.recorder import human_hold
from oneshot_lerobot.twin.sim import TwinSim
from tests.conftest import small_config

CHECK_EVERY = 5  # physics steps between tunnelling checks


def _human_run(cfg, seed, until=None, check=None):
    import mujoco

    sim = TwinSim(cfg)
    plan = make_demo_plan(cfg, seed)
    ix = sim.index
    sim.reset(seed, hold=human_hold(sim, plan))
    end = plan.duration if until is None else until
    step = 0
    while sim.time < end:
        sim.data.ctrl[ix.hand_actuators] = plan.hand_target(sim.time)
        mujoco.mj_step(sim.model, sim.data)
        step += 1
        if check is not None and step % CHECK_EVERY == 0:
            check(sim, plan.phase_at(sim.time))
    return sim, plan


def test_bed_settles():
    cfg = small_config(n_balls=60)
    sim = TwinSim(cfg)
    sim.reset(3)
    assert sim.max_ball_speed() < cfg.physics.settle_speed
    masses = sim.masses()
    assert masses.source == pytest.approx(cfg.n_balls * cfg.ball_mass)  # every ball landed in the source container
    assert np.isfinite(sim.data.qpos).all()


def test_no_ball_tunnels_through_walls_or_scoop_and_no_nan():
    cfg = small_config(n_balls=80)
    r = cfg.ball_radius
    worst = {"floor": 0.0, "wall": 0.0, "scoop": 0.0}

    def check(sim, phase):
        assert np.isfinite(sim.data.qpos).all(), "NaN in the state"
        p = sim.ball_positions()
        # nothing below the table top
        assert p[:, 2].min() > -0.5 * r
        for name in ("source", "target"):
            box = getattr(cfg, name)
            centre = sim.data.xpos[getattr(sim.index, f"{name}_body")]
            local = p - centre
            lx, ly, lz = box.inner_size
            over = (np.abs(local[:, 0]) < lx / 2) & (np.abs(local[:, 1]) < ly / 2)
            # a ball over the floor is never more than half a radius into it
            if over.any():
                worst["floor"] = max(worst["floor"], float(-(local[over, 2] - r).min()))
            # no ball centre inside a wall's slab below the rim
            in_wall_x = (np.abs(local[:, 0]) > lx / 2) & (np.abs(local[:, 0]) < lx / 2 + box.wall)
            in_wall_y = (np.abs(local[:, 1]) > ly / 2) & (np.abs(local[:, 1]) < ly / 2 + box.wall)
            band = (local[:, 2] < lz - r) & (local[:, 2] > 0) & (np.abs(local[:, 0]) < lx / 2 + box.wall) & (
                np.abs(local[:, 1]) < ly / 2 + box.wall)
            assert not ((in_wall_x | in_wall_y) & band).any(), f"a ball is inside a wall of the {name} container"
        # no ball centre inside the scoop's floor plate
        tcp = sim.data.site_xpos[sim.index.tcp_site]
        rot = sim.data.site_xmat[sim.index.tcp_site].reshape(3, 3)
        local = (p - tcp) @ rot
        half = sim.index.scoop_geometry.bowl_half
        inside_plate = (np.abs(local[:, 0]) < half[0]) & (np.abs(local[:, 1]) < half[1]) & (local[:, 2] < 0) & (
            local[:, 2] > -cfg.scoop.wall)
        assert not inside_plate.any(), f"a ball passed into the scoop's floor during {phase}"

    sim, plan = _human_run(cfg, seed=1, check=check)
    assert worst["floor"] < 0.5 * r, f"a ball sank {worst['floor'] * 1000:.1f} mm into a container floor"
    # every ball is accounted for: nothing fell through anything
    assert sum(sim.masses().as_dict().values()) == pytest.approx(cfg.n_balls * cfg.ball_mass)


def test_same_seed_same_trajectory_bit_identical():
    cfg = small_config(n_balls=30)
    a, _ = _human_run(cfg, seed=5, until=2.5)
    b, _ = _human_run(cfg, seed=5, until=2.5)
    c, _ = _human_run(cfg, seed=6, until=2.5)
    assert np.array_equal(a.data.qpos, b.data.qpos)
    assert np.array_equal(a.data.qvel, b.data.qvel)
    assert not np.array_equal(a.data.qpos, c.data.qpos)


def test_demonstration_scoops_and_transfers_balls():
    """The demonstrator really does the task: balls leave the source and arrive in the target (a full bed: a
    shallow one leaves little to scoop)."""
    cfg = small_config(n_balls=300)
    sim, plan = _human_run(cfg, seed=0, until=None)
    m = sim.masses()
    assert m.target > 5 * cfg.ball_mass
    assert m.spilled <= 2 * cfg.ball_mass
    assert [p for p, _, _ in plan.phase_spans()] == ["idle", "approach", "scoop", "lift", "move_to_goal", "unscoop"]


def test_the_controllers_rotation_error_is_geometrys():
    """The impedance loop's MuJoCo-native rotation error (a speed path) computes geometry.rotation_error."""
    from oneshot_lerobot.geometry import quat_from_rotvec, rotation_error
    from oneshot_lerobot.twin.control import orientation_error

    rng = np.random.default_rng(0)
    for _ in range(500):
        a = quat_from_rotvec(rng.uniform(-3, 3, 3))
        b = quat_from_rotvec(rng.uniform(-3, 3, 3))
        assert np.allclose(orientation_error(a, b), rotation_error(a, b), atol=1e-12)
