import dataclasses

import pytest

from oneshot_lerobot.twin.config import TwinConfig, TwinConfigError


@pytest.mark.parametrize(
    "changes, fragment",
    [
        ({"n_balls": 0}, "n_balls=0"),
        ({"ball_radius": 0.0}, "ball_radius=0.0"),
        ({"ball_radius": -0.004}, "ball_radius=-0.004"),
        ({"n_balls": 100000}, "does not fit in the source container"),
    ],
)
def test_bad_settings_are_refused_with_the_setting_named(changes, fragment):
    with pytest.raises(TwinConfigError, match=fragment):
        TwinConfig().replace(**changes).validate()


def test_container_off_the_table_is_refused():
    cfg = TwinConfig()
    off = cfg.replace(source=dataclasses.replace(cfg.source, position=(0.48, 0.1)))
    with pytest.raises(TwinConfigError, match="does not fit on the"):
        off.validate()


def test_overlapping_containers_are_refused():
    cfg = TwinConfig()
    clash = cfg.replace(target=dataclasses.replace(cfg.target, position=cfg.source.position))
    with pytest.raises(TwinConfigError, match="overlap"):
        clash.validate()


def test_randomized_is_deterministic_and_bounded():
    base = TwinConfig()
    a, b = base.randomized(7, container_shift=0.03), base.randomized(7, container_shift=0.03)
    c = base.randomized(8, container_shift=0.03)
    assert a == b
    assert a.source.position != c.source.position
    for box, ref in ((a.source, base.source), (a.target, base.target)):
        assert all(abs(p - q) <= 0.03 for p, q in zip(box.position, ref.position))
    counts = {base.randomized(s, ball_range=(270, 330)).n_balls for s in range(20)}
    assert min(counts) >= 270 and max(counts) <= 330 and len(counts) > 1


def test_ball_mass_is_steel():
    cfg = TwinConfig(ball_radius=0.005)
    assert cfg.ball_mass == pytest.approx(7850 * 4 / 3 * 3.141592653589793 * 0.005**3)
    assert 0.0040 < cfg.ball_mass < 0.0042  # a 10 mm steel bearing weighs about 4.1 g
