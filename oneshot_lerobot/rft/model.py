"""Resistive force theory (RFT) on the scoop: the tool as plates, and the force a granular bed puts on them.

RFT (Li, Zhang & Goldman 2013; Zhang & Goldman 2014) says the stress on a small plate element moving slowly
through a granular bed depends only on its depth |z| below the free surface, its orientation and its direction of
motion, and that the elements add up. So the tool is cut into plates (`scoop_plates`, from the object database's
scoop dimensions: bowl floor, side walls, back wall, the lip's cutting edges), each with a centre, an outward normal
and an area in the tool frame; for a tool pose and velocity only the **submerged** (depth > 0) and **leading**
(n . v > 0) plates feel the bed, and their forces and moments about the TCP add up.

Each thin wall is two faces (inner and outer) with opposite normals: exactly one of them leads, so a wall acts as
the two-sided plate both laws describe. A face moving exactly along itself (|n . v| below TANGENT_TOLERANCE)
counts half, as does its partner face, so the force stays continuous when a face turns from leading to trailing.

Two stress laws (`LI2013`, `ZHANG2014`), each a callable on world-frame normals, plate velocity directions and
depths, returning the force per plate:

- Li, Zhang & Goldman 2013 (Science 339:1408), the vertical-plane RFT: stress = zeta * alpha(beta, gamma) * |z| on
  the plate's area projected onto the vertical plane of motion, with alpha_z (up) and alpha_x (against the
  horizontal motion) from the Fourier series with the generic coefficients (GENERIC_COEFFICIENTS, N/cm^3, converted
  to N/m^3 here), scaled by the material factor zeta. beta: the plate's angle from the horizontal direction of
  motion (counter-clockwise, z up; a leading face pointing forward and down has beta > 0); gamma: the velocity's
  angle below the horizontal (gamma > 0 digs in). alpha_z(0, pi/2) = A00 + A10 + B11 + B01 + B-11.
- The paper's form (Zhang & Goldman 2014, the paper's eq. for granular media): dF = -k rho g |z| [f_perp(v.n) n +
  (v.t) t] dA with f_perp(v.n) = (1 + C / sqrt(tan^2 gamma0 + (v.n)^2)) v.n, t the plate's tangential direction
  of motion; 2 r ds of the slender-body form is the plate's area dA here. rho is the bed's bulk density.

The model is quasi-static: the speed's magnitude does not matter, only its direction. SI units inside (m, N, rad).
Plain numpy, vectorised over poses and plates.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from ..geometry import quat_to_matrix

GRAVITY = 9.81  # m/s^2
N_PER_CM3 = 1e6  # N/m^3 in one N/cm^3
STEEL_DENSITY = 7850.0  # kg/m^3, the twin's (and the paper's) ball bearings
PACKING_FRACTION = 0.6  # random close packing of spheres: bulk density = PACKING_FRACTION * grain density
DEFAULT_BULK_DENSITY = PACKING_FRACTION * STEEL_DENSITY  # kg/m^3, an a-priori guess that k absorbs
PLATE_SIZE = 0.005  # m: faces are cut into cells no larger than this (a ball radius of the twin's bed)
TANGENT_TOLERANCE = 1e-6  # |n . v| below this: the face moves along itself and counts half (its partner the other)
CAPACITY_GRID = 12  # points per axis sampling the bowl's interior for its capacity
MIN_SPEED = 1e-9  # m/s (or m per step): slower plates feel nothing (no direction of motion)

# Li, Zhang & Goldman 2013, generic coefficients of the Fourier fit, N/cm^3 (m, n) -> value
GENERIC_COEFFICIENTS: dict[str, float] = {
    "A00": 0.206, "A10": 0.169, "B11": 0.212, "B01": 0.358, "B-11": 0.055,
    "C11": -0.124, "C01": 0.253, "C-11": 0.007, "D10": 0.088,
}
LI_ZETA_GLASS = 0.33  # the material factor Li et al. report for glass beads (a starting value; calibrate)
ZHANG_K_GLASS = 2.5  # k for 0.3 mm glass beads (Zhang & Goldman 2014; the paper)
ZHANG_C_DEFAULT = 1.0  # f_perp's shape: C and tan(gamma0), starting values before calibration
ZHANG_TAN_GAMMA0_DEFAULT = math.tan(0.3)

LI2013 = "li2013"
ZHANG2014 = "zhang2014"
LAWS = (LI2013, ZHANG2014)


# ------------------------------------------------------------------------------------------------ plates
@dataclass(frozen=True)
class Plates:
    """The tool cut into small plates, in the tool frame: centres (n, 3) m, unit outward normals (n, 3), areas (n,)
    m^2, and which face each belongs to (`faces[part[i]]`)."""

    centres: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    part: np.ndarray
    faces: tuple[str, ...]
    hull: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (8, 3) corners of the tool's box

    def __len__(self) -> int:
        return len(self.areas)

    def face_area(self, face: str) -> float:
        return float(self.areas[self.part == self.faces.index(face)].sum())

    @property
    def total_area(self) -> float:
        return float(self.areas.sum())


def _face(origin, u_axis, v_axis, u_len: float, v_len: float, normal, cell: float):
    """A rectangle origin + s u + t v (s in [0, u_len], t in [0, v_len]) cut into cells of at most `cell`."""
    nu, nv = max(int(math.ceil(u_len / cell - 1e-9)), 1), max(int(math.ceil(v_len / cell - 1e-9)), 1)
    s = (np.arange(nu) + 0.5) * (u_len / nu)
    t = (np.arange(nv) + 0.5) * (v_len / nv)
    ss, tt = np.meshgrid(s, t, indexing="ij")
    centres = (np.asarray(origin, float)[None, :] + ss.reshape(-1, 1) * np.asarray(u_axis, float)
               + tt.reshape(-1, 1) * np.asarray(v_axis, float))
    areas = np.full(len(centres), u_len * v_len / (nu * nv))
    normals = np.tile(np.asarray(normal, float), (len(centres), 1))
    return centres, normals, areas


def scoop_plates(dimensions: Mapping[str, float], *, cell: float = PLATE_SIZE) -> Plates:
    """The scoop of the object database (`shape: scoop`; bowl_length L, bowl_width W, wall_height H, wall w) as
    plates in its tool frame: origin at the bowl floor's top-face centre, x towards the lip, z out of the bowl.

    Faces: the floor's top (inside, W wide) and bottom (W + 2w wide), each side wall's inside and outside (the
    outside running down the floor's edge), the back wall's inside (facing the lip) and outside, and the cutting
    edges at the front (the floor's lip and the side walls' front edges) and the walls' tops. The handle is left
    out: it rises out of the bed behind the bowl."""
    try:
        L, W, H, w = (float(dimensions[k]) for k in ("bowl_length", "bowl_width", "wall_height", "wall"))
    except KeyError as exc:
        raise ValueError(f"scoop dimensions lack {exc.args[0]!r} (need bowl_length, bowl_width, wall_height, "
                         "wall)") from None
    if min(L, W, H, w) <= 0:
        raise ValueError(f"scoop dimensions must be > 0 m, got {dict(dimensions)}")
    ex, ey, ez = np.eye(3)
    yo = W / 2 + w  # outer half width
    specs: list[tuple[str, tuple]] = [
        ("floor_inside", ((-L / 2, -W / 2, 0.0), ex, ey, L, W, ez)),
        ("floor_outside", ((-L / 2, -yo, -w), ex, ey, L, 2 * yo, -ez)),
        ("left_inside", ((-L / 2, W / 2, 0.0), ex, ez, L, H, -ey)),
        ("left_outside", ((-L / 2, yo, -w), ex, ez, L, H + w, ey)),
        ("right_inside", ((-L / 2, -W / 2, 0.0), ex, ez, L, H, ey)),
        ("right_outside", ((-L / 2, -yo, -w), ex, ez, L, H + w, -ey)),
        ("back_inside", ((-L / 2, -W / 2, 0.0), ey, ez, W, H, ex)),
        ("back_outside", ((-L / 2 - w, -yo, -w), ey, ez, 2 * yo, H + w, -ex)),
        ("lip_floor", ((L / 2, -yo, -w), ey, ez, 2 * yo, w, ex)),
        ("lip_left", ((L / 2, W / 2, 0.0), ey, ez, w, H, ex)),
        ("lip_right", ((L / 2, -yo, 0.0), ey, ez, w, H, ex)),
        ("top_left", ((-L / 2, W / 2, H), ex, ey, L, w, ez)),
        ("top_right", ((-L / 2, -yo, H), ex, ey, L, w, ez)),
        ("top_back", ((-L / 2 - w, -yo, H), ex, ey, w, 2 * yo, ez)),
    ]
    centres, normals, areas, part = [], [], [], []
    for i, (_, (origin, u, v, ul, vl, n)) in enumerate(specs):
        c, nn, a = _face(origin, u, v, ul, vl, n, cell)
        centres.append(c)
        normals.append(nn)
        areas.append(a)
        part.append(np.full(len(a), i))
    hull = np.array([[x, y, z] for x in (-L / 2 - w, L / 2) for y in (-yo, yo) for z in (-w, H)])
    return Plates(np.concatenate(centres), np.concatenate(normals), np.concatenate(areas), np.concatenate(part),
                  tuple(name for name, _ in specs), hull)


def scoop_opening(dimensions: Mapping[str, float], *, cell: float = PLATE_SIZE) -> Plates:
    """The bowl's open front (x = L/2, W wide, H high, normal +x out of the bowl) as cells: what flows in through
    them is what the scoop picks up (the filling the least-resistance path must keep)."""
    L, W, H = (float(dimensions[k]) for k in ("bowl_length", "bowl_width", "wall_height"))
    ex, ey, ez = np.eye(3)
    c, n, a = _face((L / 2, -W / 2, 0.0), ey, ez, W, H, -ex, cell)  # normal: the way material enters the bowl
    return Plates(c, n, a, np.zeros(len(a), dtype=int), ("opening",))


def scoop_dimensions(database, tool_id: str = "scoop") -> dict[str, float]:
    """The scoop's dimensions from an object database (`perception.objects.ObjectDatabase`)."""
    spec = database[tool_id]
    if spec.shape != "scoop":
        raise ValueError(f"object {tool_id!r} is a {spec.shape}, not a scoop")
    return dict(spec.dimensions)


# ------------------------------------------------------------------------------------------------ stress laws
def li_alpha(beta: np.ndarray, gamma: np.ndarray, coefficients: Mapping[str, float] = GENERIC_COEFFICIENTS
             ) -> tuple[np.ndarray, np.ndarray]:
    """(alpha_x, alpha_z) in the coefficients' units (N/cm^3 for the generic ones), Li et al. 2013's series:
    alpha_z = sum_{m=-1..1, n=0..1} A_mn cos 2pi(m beta/pi + n gamma/2pi) + B_mn sin 2pi(m beta/pi + n gamma/2pi),
    alpha_x = sum C_mn cos(...) + D_mn sin(...); with the nine non-zero generic terms:
    alpha_z = A00 + A10 cos 2b + B11 sin(2b + g) + B01 sin g + B-11 sin(-2b + g),
    alpha_x = C11 cos(2b + g) + C01 cos g + C-11 cos(-2b + g) + D10 sin 2b.
    alpha_z is up; alpha_x is against the horizontal direction of motion."""
    c = coefficients
    b2 = 2.0 * np.asarray(beta, float)
    g = np.asarray(gamma, float)
    az = (c["A00"] + c["A10"] * np.cos(b2) + c["B11"] * np.sin(b2 + g) + c["B01"] * np.sin(g)
          + c["B-11"] * np.sin(-b2 + g))
    ax = c["C11"] * np.cos(b2 + g) + c["C01"] * np.cos(g) + c["C-11"] * np.cos(-b2 + g) + c["D10"] * np.sin(b2)
    return ax, az


@dataclass(frozen=True)
class LiLaw:
    """Li, Zhang & Goldman 2013 with the generic coefficients scaled by the material factor `zeta`."""

    zeta: float = LI_ZETA_GLASS
    coefficients: Mapping[str, float] = field(default_factory=lambda: dict(GENERIC_COEFFICIENTS))
    name: str = LI2013

    def __call__(self, normals: np.ndarray, vdir: np.ndarray, depth: np.ndarray, areas: np.ndarray) -> np.ndarray:
        """Force (..., 3) N on plates with world normals (..., 3), unit velocity directions (..., 3), depths (...)
        m > 0 and areas (...) m^2 (only the leading, submerged plates are passed in)."""
        vh = vdir[..., :2]
        vh_norm = np.linalg.norm(vh, axis=-1)
        nh = normals[..., :2]
        nh_norm = np.linalg.norm(nh, axis=-1)
        # the horizontal axis of the plane of motion: the velocity's; for a vertical motion the normal's
        moving = vh_norm > MIN_SPEED
        safe_v = np.where(moving, vh_norm, 1.0)
        safe_n = np.where(nh_norm > MIN_SPEED, nh_norm, 1.0)
        xh = np.where(moving[..., None], vh / safe_v[..., None],
                      np.where((nh_norm > MIN_SPEED)[..., None], nh / safe_n[..., None], np.array([1.0, 0.0])))
        gamma = np.arctan2(-vdir[..., 2], np.where(moving, vh_norm, 0.0))
        nx = (normals[..., :2] * xh).sum(-1)
        nz = normals[..., 2]
        in_plane = np.hypot(nx, nz)  # the share of the plate's area facing the plane of motion
        beta = np.arctan2(-nx, nz)  # the plate's line in that plane, from the motion's horizontal (period pi)
        ax, az = li_alpha(beta, gamma, self.coefficients)
        stress = self.zeta * N_PER_CM3 * depth * areas * in_plane
        force = np.zeros(normals.shape)
        force[..., :2] = -(stress * ax)[..., None] * xh
        force[..., 2] = stress * az
        return force

    def params(self) -> dict[str, float]:
        return {"zeta": self.zeta}


@dataclass(frozen=True)
class ZhangLaw:
    """The paper's form (Zhang & Goldman 2014): k, the bulk density rho, and f_perp's shape C and tan(gamma0)."""

    k: float = ZHANG_K_GLASS
    C: float = ZHANG_C_DEFAULT
    tan_gamma0: float = ZHANG_TAN_GAMMA0_DEFAULT
    rho: float = DEFAULT_BULK_DENSITY
    name: str = ZHANG2014

    def f_perp(self, vn: np.ndarray) -> np.ndarray:
        vn = np.asarray(vn, float)
        return (1.0 + self.C / np.sqrt(self.tan_gamma0**2 + vn**2)) * vn

    def __call__(self, normals: np.ndarray, vdir: np.ndarray, depth: np.ndarray, areas: np.ndarray) -> np.ndarray:
        vn = (normals * vdir).sum(-1)
        tangential = vdir - vn[..., None] * normals  # (v.t) t
        pressure = self.k * self.rho * GRAVITY * depth * areas
        return -pressure[..., None] * (self.f_perp(vn)[..., None] * normals + tangential)

    def params(self) -> dict[str, float]:
        return {"k": self.k, "C": self.C, "tan_gamma0": self.tan_gamma0, "rho": self.rho}


def _rotations(quats: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation matrices of (T, 4) quaternions w x y z (normalised here)."""
    q = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], axis=1)


StressLaw = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
Surface = float | Callable[[np.ndarray, np.ndarray], np.ndarray]


def surface_height(surface: Surface, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The bed's free-surface height (m, the poses' frame) under each point: a constant or a height map."""
    if callable(surface):
        return np.asarray(surface(x, y), float)
    return np.full(np.shape(x), float(surface))


# ------------------------------------------------------------------------------------------------ the model
@dataclass(frozen=True)
class RFTModel:
    """The tool's plates and one stress law: force, moment and work of the bed on the tool.

    Poses are positions (T, 3) m and unit quaternions (T, 4) w x y z of the tool frame (the TCP) in a frame whose z
    is up (the world, or a container's frame); `surface` is the bed's surface height in that frame (a number, or a
    callable height map z_s(x, y))."""

    plates: Plates
    law: StressLaw
    opening: Plates | None = None  # the bowl's open front (`scoop_opening`), for the swept volume

    def world_plates(self, positions: np.ndarray, quats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Plate centres and normals (T, n, 3) in the poses' frame."""
        positions = np.atleast_2d(np.asarray(positions, float))
        quats = np.atleast_2d(np.asarray(quats, float))
        Rt = _rotations(quats).transpose(0, 2, 1)
        return positions[:, None, :] + self.plates.centres @ Rt, self.plates.normals @ Rt

    def plate_forces(self, centres: np.ndarray, normals: np.ndarray, motion: np.ndarray, surface: Surface
                     ) -> np.ndarray:
        """Force (T, n, 3) on each plate at centres/normals (T, n, 3) moving along `motion` (T, n, 3; a velocity
        or a displacement: only its direction counts): zero unless submerged and leading."""
        depth = surface_height(surface, centres[..., 0], centres[..., 1]) - centres[..., 2]
        speed = np.linalg.norm(motion, axis=-1)
        vdir = motion / np.where(speed > MIN_SPEED, speed, 1.0)[..., None]
        vn = (normals * vdir).sum(-1)
        weight = np.where(vn > TANGENT_TOLERANCE, 1.0, np.where(vn >= -TANGENT_TOLERANCE, 0.5, 0.0))
        weight = weight * (depth > 0) * (speed > MIN_SPEED)
        force = np.zeros(centres.shape)
        active = weight > 0
        if np.any(active):
            areas = np.broadcast_to(self.plates.areas, depth.shape)
            force[active] = self.law(normals[active], vdir[active], depth[active], areas[active] * weight[active])
        return force

    def wrench(self, positions: np.ndarray, quats: np.ndarray, velocities: np.ndarray, surface: Surface,
               angular_velocities: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(force (T, 3) N, moment about the TCP (T, 3) N m) of the bed on the tool at each pose, the tool moving
        with linear velocity (T, 3) (and angular velocity (T, 3), rad/s, world frame, if given)."""
        centres, normals = self.world_plates(positions, quats)
        positions = np.atleast_2d(np.asarray(positions, float))
        arms = centres - positions[:, None, :]
        v = np.broadcast_to(np.atleast_2d(np.asarray(velocities, float))[:, None, :], centres.shape)
        if angular_velocities is not None:
            w = np.atleast_2d(np.asarray(angular_velocities, float))[:, None, :]
            v = v + np.cross(np.broadcast_to(w, arms.shape), arms)
        f = self.plate_forces(centres, normals, v, surface)
        return f.sum(axis=1), np.cross(arms, f).sum(axis=1)

    def force(self, position, quat, velocity, surface: Surface) -> np.ndarray:
        """The force (3,) N on the tool at one pose."""
        f, _ = self.wrench(np.asarray(position)[None], np.asarray(quat)[None], np.asarray(velocity)[None], surface)
        return f[0]

    def work_along(self, positions: np.ndarray, quats: np.ndarray, surface: Surface) -> float:
        """The RFT work (J) against the bed along a pose trajectory (T, 3) / (T, 4): the resistance, sum over
        segments and plates of -F . ds, each plate's displacement ds taken from its own motion (rotation
        included) and its force at the segment's midpoint."""
        return float(self.work_profile(positions, quats, surface).sum())

    def work_profile(self, positions: np.ndarray, quats: np.ndarray, surface: Surface) -> np.ndarray:
        """The resistance work (J) of each of the T-1 segments of a pose trajectory."""
        centres, normals = self.world_plates(positions, quats)
        if len(centres) < 2:
            return np.zeros(0)
        ds = centres[1:] - centres[:-1]
        mid_c = 0.5 * (centres[1:] + centres[:-1])
        mid_n = normals[1:] + normals[:-1]
        mid_n /= np.maximum(np.linalg.norm(mid_n, axis=-1, keepdims=True), MIN_SPEED)
        f = self.plate_forces(mid_c, mid_n, ds, surface)
        return -(f * ds).sum(axis=(1, 2))

    def swept_volume(self, positions: np.ndarray, quats: np.ndarray, surface: Surface) -> float:
        """The bed volume (m^3) that flows into the bowl through its open front along a pose trajectory: the
        submerged opening cells' displacement against their inward normal, summed (what filling needs)."""
        if self.opening is None:
            raise ValueError("this RFT model has no bowl opening (build it with scoop_model)")
        positions = np.atleast_2d(np.asarray(positions, float))
        quats = np.atleast_2d(np.asarray(quats, float))
        Rt = _rotations(quats).transpose(0, 2, 1)
        centres = positions[:, None, :] + self.opening.centres @ Rt
        inward = self.opening.normals @ Rt
        if len(centres) < 2:
            return 0.0
        mid = 0.5 * (centres[1:] + centres[:-1])
        depth = surface_height(surface, mid[..., 0], mid[..., 1]) - mid[..., 2]
        # the opening moves forward (-inward): material crosses it into the bowl
        flow = -((centres[1:] - centres[:-1]) * 0.5 * (inward[1:] + inward[:-1])).sum(-1)
        return float((np.clip(flow, 0.0, None) * (depth > 0) * self.opening.areas).sum())

    def capacity(self, quat: np.ndarray) -> float:
        """The volume (m^3) the bowl holds at rest in this orientation: its interior (from the opening's extent:
        L x W x H) below the lowest point of its rim (the open front's edges and the walls' tops), where it spills."""
        if self.opening is None:
            raise ValueError("this RFT model has no bowl opening (build it with scoop_model)")
        o = self.opening.centres
        cell_w = float(np.sqrt(self.opening.areas[0]))
        half_l = float(o[0, 0])
        half_w = float(np.max(np.abs(o[:, 1]))) + cell_w / 2
        height = float(np.max(o[:, 2])) + cell_w / 2
        R = quat_to_matrix(np.asarray(quat, float) / np.linalg.norm(quat))
        rim = np.array([[x, y, z] for x in (-half_l, half_l) for y in (-half_w, half_w) for z in (height,)]
                       + [[half_l, y, 0.0] for y in (-half_w, half_w)])
        spill = float((rim @ R.T)[:, 2].min())
        g = (np.arange(CAPACITY_GRID) + 0.5) / CAPACITY_GRID
        xs, ys, zs = np.meshgrid(-half_l + 2 * half_l * g, -half_w + 2 * half_w * g, height * g, indexing="ij")
        inside = np.stack([xs.ravel(), ys.ravel(), zs.ravel()], axis=1) @ R.T
        return float((inside[:, 2] < spill).mean() * (2 * half_l) * (2 * half_w) * height)

    def retained_volume(self, positions: np.ndarray, quats: np.ndarray, surface: Surface) -> float:
        """What the scoop keeps at the path's end (m^3 of bed): the swept volume, at most the bowl's capacity in
        the last pose's orientation."""
        quats = np.atleast_2d(np.asarray(quats, float))
        return min(self.swept_volume(positions, quats, surface), self.capacity(quats[-1]))

    def lowest_point(self, quat: np.ndarray) -> float:
        """How far below the TCP (m, > 0 below) the tool's lowest corner reaches at this orientation."""
        R = quat_to_matrix(np.asarray(quat, float) / np.linalg.norm(quat))
        points = self.plates.hull if len(self.plates.hull) else self.plates.centres
        return float(-(points @ R.T)[:, 2].min())


def make_law(name: str, params: Mapping[str, float] | None = None) -> StressLaw:
    """A stress law by name (LAWS) with its parameters (`LiLaw.params()` / `ZhangLaw.params()` keys)."""
    params = dict(params or {})
    if name == LI2013:
        return LiLaw(**params)
    if name == ZHANG2014:
        return ZhangLaw(**params)
    raise ValueError(f"unknown RFT law {name!r} (choose one of {', '.join(LAWS)})")


def scoop_model(dimensions: Mapping[str, float], law: StressLaw | None = None, *, cell: float = PLATE_SIZE
                ) -> RFTModel:
    """The scoop of `dimensions` under `law` (default: Li et al. 2013 with zeta for glass beads), with its opening."""
    return RFTModel(scoop_plates(dimensions, cell=cell), law if law is not None else LiLaw(),
                    scoop_opening(dimensions, cell=cell))
