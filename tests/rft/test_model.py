"""The RFT model: plate geometry, which plates feel the bed, how the force scales, and Li et al.'s coefficients."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oneshot_lerobot.geometry import yaw_pitch_quat
from oneshot_lerobot.perception.objects import load_objects
from oneshot_lerobot.resources import TWIN_OBJECTS
from oneshot_lerobot.rft.model import (
    GENERIC_COEFFICIENTS,
    N_PER_CM3,
    LiLaw,
    Plates,
    RFTModel,
    ZhangLaw,
    li_alpha,
    scoop_dimensions,
    scoop_model,
    scoop_plates,
)

DIMS = scoop_dimensions(load_objects(TWIN_OBJECTS))
LEVEL = yaw_pitch_quat(0.0, 0.0)


def single_plate(normal, area=1e-4, centre=(0.0, 0.0, 0.0)) -> Plates:
    return Plates(np.array([centre], float), np.array([normal], float), np.array([area]), np.zeros(1, int),
                  ("plate",))


def test_scoop_plates_areas_and_normals():
    L, W, H, w = DIMS["bowl_length"], DIMS["bowl_width"], DIMS["wall_height"], DIMS["wall"]
    p = scoop_plates(DIMS)
    assert np.allclose(np.linalg.norm(p.normals, axis=1), 1.0)
    yo = W / 2 + w
    expected = {
        "floor_inside": L * W, "floor_outside": L * 2 * yo, "left_inside": L * H, "left_outside": L * (H + w),
        "back_inside": W * H, "back_outside": 2 * yo * (H + w), "lip_floor": 2 * yo * w, "lip_left": w * H,
        "top_back": w * 2 * yo,
    }
    for face, area in expected.items():
        assert p.face_area(face) == pytest.approx(area, rel=1e-9), face
    total = (L * W + L * 2 * yo + 2 * L * H + 2 * L * (H + w) + W * H + 2 * yo * (H + w) + 2 * yo * w + 2 * w * H
             + 2 * L * w + w * 2 * yo)
    assert p.total_area == pytest.approx(total, rel=1e-9)
    # every face's cells lie on the face: the floor's underside at z = -wall, the back wall's inside at x = -L/2
    assert np.allclose(p.centres[p.part == p.faces.index("floor_outside"), 2], -w)
    assert np.allclose(p.centres[p.part == p.faces.index("back_inside"), 0], -L / 2)


def test_plate_out_of_the_bed_and_trailing_plate_feel_nothing():
    for law in (LiLaw(), ZhangLaw()):
        model = RFTModel(single_plate([1.0, 0.0, 0.0]), law)
        assert np.allclose(model.force([0, 0, 0.02], LEVEL, [1, 0, 0], surface=0.01), 0.0)  # above the surface
        assert np.allclose(model.force([0, 0, 0.0], LEVEL, [-1, 0, 0], surface=0.01), 0.0)  # trailing
        leading = model.force([0, 0, 0.0], LEVEL, [1, 0, 0], surface=0.01)
        assert leading[0] < 0  # leading and submerged: pushed back


@pytest.mark.parametrize("law", [LiLaw(), ZhangLaw()], ids=["li2013", "zhang2014"])
def test_force_linear_in_depth_and_area(law):
    model = RFTModel(single_plate([1.0, 0.0, 0.0]), law)
    f1 = model.force([0, 0, -0.01], LEVEL, [1, 0, 0], surface=0.0)
    f2 = model.force([0, 0, -0.02], LEVEL, [1, 0, 0], surface=0.0)
    assert np.allclose(f2, 2 * f1)
    bigger = RFTModel(single_plate([1.0, 0.0, 0.0], area=3e-4), law)
    assert np.allclose(bigger.force([0, 0, -0.01], LEVEL, [1, 0, 0], surface=0.0), 3 * f1)
    # the scoop: deeper is more, and a wider scoop too
    scoop = scoop_model(DIMS, law)
    drags = [-scoop.force([0, 0, 0.03 - d], LEVEL, [1, 0, 0], surface=0.03)[0] for d in (0.005, 0.01, 0.02)]
    assert 0 < drags[0] < drags[1] < drags[2]
    wider = scoop_model({**DIMS, "bowl_width": 1.5 * DIMS["bowl_width"]}, law)
    wide_drag = -wider.force([0, 0, 0.02], LEVEL, [1, 0, 0], surface=0.03)[0]
    assert wide_drag > drags[1] > 0  # a wider back wall and floor lead: more force


def test_li_alpha_published_values():
    c = GENERIC_COEFFICIENTS
    ax, az = li_alpha(0.0, math.pi / 2)  # a horizontal plate pushed straight down
    assert az == pytest.approx(c["A00"] + c["A10"] + c["B11"] + c["B01"] + c["B-11"])
    assert az == pytest.approx(1.0, abs=1e-9)  # the generic coefficients are normalised so
    assert ax == pytest.approx(0.0, abs=1e-12)
    ax, az = li_alpha(math.pi / 2, 0.0)  # a vertical plate dragged horizontally: the plough
    assert ax == pytest.approx(-c["C11"] + c["C01"] - c["C-11"])
    assert az == pytest.approx(c["A00"] - c["A10"])
    _, az_up = li_alpha(0.0, -math.pi / 2)  # pulled straight up: the bed holds it down
    assert az_up == pytest.approx(c["A00"] + c["A10"] - c["B11"] - c["B01"] - c["B-11"])
    assert az_up < 0
    # a plate whose leading face points forward and down (beta > 0) feels more than its mirror image
    assert li_alpha(math.pi / 4, 0.0)[0] > li_alpha(-math.pi / 4, 0.0)[0]


def test_li_law_units_and_directions():
    zeta, depth, area = 0.5, 0.02, 1e-4
    model = RFTModel(single_plate([0.0, 0.0, -1.0], area=area), LiLaw(zeta=zeta))
    f = model.force([0, 0, -depth], LEVEL, [0, 0, -1], surface=0.0)  # pushed down
    assert f[2] == pytest.approx(zeta * 1.0 * N_PER_CM3 * depth * area)  # alpha_z(0, pi/2) = 1 N/cm^3
    assert abs(f[0]) < 1e-9 and abs(f[1]) < 1e-9
    plough = RFTModel(single_plate([0.0, 1.0, 0.0], area=area), LiLaw(zeta=zeta))
    f = plough.force([0, 0, -depth], LEVEL, [0, 1, 0], surface=0.0)  # dragged along y, facing +y
    c = GENERIC_COEFFICIENTS
    assert f[1] == pytest.approx(-zeta * (-c["C11"] + c["C01"] - c["C-11"]) * N_PER_CM3 * depth * area)


def test_zhang_law_matches_the_paper_form():
    law = ZhangLaw(k=2.0, C=0.5, tan_gamma0=0.4, rho=4000.0)
    n = np.array([[1.0, 0.0, 0.0]])
    v = np.array([[math.cos(0.3), 0.0, -math.sin(0.3)]])
    f = law(n, v, np.array([0.01]), np.array([1e-4]))[0]
    vn = v[0] @ n[0]
    f_perp = (1 + 0.5 / math.sqrt(0.4**2 + vn**2)) * vn
    expected = -2.0 * 4000.0 * 9.81 * 0.01 * 1e-4 * (f_perp * n[0] + (v[0] - vn * n[0]))
    assert np.allclose(f, expected)


def test_work_along_a_drag_is_force_times_distance():
    model = scoop_model(DIMS, ZhangLaw())
    xs = np.linspace(0.0, 0.05, 11)
    positions = np.c_[xs, np.zeros(11), np.full(11, 0.02)]
    quats = np.tile(LEVEL, (11, 1))
    work = model.work_along(positions, quats, surface=0.03)
    drag = -model.force(positions[0], LEVEL, [1, 0, 0], surface=0.03)[0]
    assert work == pytest.approx(drag * 0.05, rel=1e-6)
    assert model.swept_volume(positions, quats, 0.03) == pytest.approx(
        0.05 * DIMS["bowl_width"] * 0.01, rel=0.1)  # the opening's submerged 1 cm, 5 cm forward
    assert model.work_along(positions[::-1], quats, surface=0.0) == 0.0  # out of the bed: no work
