"""One seedable configuration object for the MuJoCo twin of the scooping cell.

Everything that shapes the scene (ball bed, containers, scoop, camera, physics settings) lives here so that a
scene is reproducible from a config plus a seed, and so that bad settings are refused before any MuJoCo call with
one line that names the setting. Units are SI (m, kg, s, rad); the world frame has its origin at the centre of
the table top, z up, x away from the robot.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..constants import CAMERA_FOCAL_PX, CAMERA_HEIGHT, CAMERA_WIDTH
from ..errors import OneShotError

STEEL_DENSITY = 7850.0  # kg/m^3
GRAVITY = 9.81  # m/s^2

Operator = Literal["human", "robot"]


class TwinConfigError(OneShotError, ValueError):
    """A twin setting that cannot produce a sound scene; the message is one line naming the setting."""


@dataclass(frozen=True)
class ContainerConfig:
    """An open box: inner size (x, y, z) in m, wall thickness, and where its floor centre sits on the table."""

    inner_size: tuple[float, float, float]
    position: tuple[float, float]  # (x, y) of the floor centre on the table top
    wall: float = 0.006
    mass: float = 0.4  # kg, what the object database will say

    @property
    def outer_half_extent(self) -> tuple[float, float]:
        return (self.inner_size[0] / 2 + self.wall, self.inner_size[1] / 2 + self.wall)


@dataclass(frozen=True)
class ScoopConfig:
    """A flat-bottomed scoop: open at the front (+x of the scoop frame), walls left, right and back."""

    bowl_length: float = 0.065
    bowl_width: float = 0.055
    wall_height: float = 0.028
    wall: float = 0.005  # thick enough that 5 mm balls do not tunnel at 2 ms
    handle_length: float = 0.13
    handle_rise: float = 0.45  # rad, the handle rises from the back wall towards the hand
    mass: float = 0.18  # kg, scoop without payload


@dataclass(frozen=True)
class CameraConfig:
    """A Kinect-like RGB-D camera above the table, pinhole intrinsics in pixels."""

    width: int = CAMERA_WIDTH  # px
    height: int = CAMERA_HEIGHT  # px
    fx: float = CAMERA_FOCAL_PX  # px
    fy: float = CAMERA_FOCAL_PX
    position: tuple[float, float, float] = (0.0, -0.42, 0.78)
    look_at: tuple[float, float, float] = (0.0, -0.02, 0.0)
    depth_min: float = 0.4  # m, Kinect's near limit: closer reads 0 (invalid)
    depth_max: float = 4.0  # m
    latency: float = 0.035  # s, header stamp lags the exposure by this much on the real driver
    rate: float = 30.0  # Hz

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0

    @property
    def fovy_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.fy)))

    def intrinsics(self) -> np.ndarray:
        """The 3x3 camera matrix K, as in sensor_msgs/CameraInfo."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class PhysicsConfig:
    """Solver settings measured to hold a granular bed of ~300 balls near real time on one CPU core: CG (Newton is
    unusable for piles), a 2 ms step with `implicitfast` (balls tunnel through a thin moving scoop at larger steps).
    On a settled bed CG converges in about 2 of its 20 iterations, so a step costs its contacts' constraint rows,
    not the iterations."""

    timestep: float = 0.002
    iterations: int = 20
    ls_iterations: int = 10
    tolerance: float = 1e-5  # measured: 1e-6 costs ~20% more on a settled bed with no visible difference
    ball_friction: float = 0.5
    wall_friction: float = 0.6
    settle_time: float = 1.5  # s simulated after dropping the bed
    settle_speed: float = 0.05  # m/s, every ball slower than this once settled


@dataclass(frozen=True)
class TwinConfig:
    """The whole cell. `seed` randomizes what `randomized()` varies; the scene itself is a pure function of the config."""

    n_balls: int = 300
    ball_radius: float = 0.005
    ball_density: float = STEEL_DENSITY
    table_size: tuple[float, float] = (1.0, 1.0)
    source: ContainerConfig = ContainerConfig(inner_size=(0.13, 0.10, 0.06), position=(0.02, 0.13))
    target: ContainerConfig = ContainerConfig(inner_size=(0.13, 0.10, 0.06), position=(0.02, -0.13))
    scoop: ScoopConfig = ScoopConfig()
    camera: CameraConfig = CameraConfig()
    physics: PhysicsConfig = PhysicsConfig()
    operator: Operator = "human"
    robot_base: tuple[float, float, float] = (-0.6, -0.25, 0.15)  # Baxter torso frame in the world: chosen by a
    # reachability scan so that digging in either container and pouring over the other stay clear of joint limits
    arm_mjcf: str | None = None  # path of another arm's MJCF to use instead of the built-in Baxter arm
    arm_ee_site: str = "right_hand"  # end-effector site name inside arm_mjcf
    markers: bool = True
    render_quality: Literal["fast", "fine"] = "fast"
    seed: int = 0

    @property
    def ball_mass(self) -> float:
        return self.ball_density * 4.0 / 3.0 * math.pi * self.ball_radius**3

    def replace(self, **changes: object) -> TwinConfig:
        return dataclasses.replace(self, **changes)

    def validate(self) -> TwinConfig:
        """Refuse settings that cannot make a sound scene; returns self so it chains."""
        if self.n_balls < 1:
            raise TwinConfigError(f"n_balls={self.n_balls}: the bed needs at least 1 ball")
        if not self.ball_radius > 0:
            raise TwinConfigError(f"ball_radius={self.ball_radius}: a radius must be > 0 m")
        if not self.ball_density > 0:
            raise TwinConfigError(f"ball_density={self.ball_density}: a density must be > 0 kg/m^3")
        half_table = (self.table_size[0] / 2, self.table_size[1] / 2)
        for name, box in (("source", self.source), ("target", self.target)):
            if min(box.inner_size) <= 2 * self.ball_radius:
                raise TwinConfigError(f"{name}.inner_size={box.inner_size}: each side must exceed a ball diameter")
            ext = box.outer_half_extent
            for axis in (0, 1):
                if abs(box.position[axis]) + ext[axis] > half_table[axis]:
                    raise TwinConfigError(
                        f"{name} container at {box.position} does not fit on the {self.table_size} m table"
                    )
        if _boxes_overlap(self.source, self.target):
            raise TwinConfigError(f"source at {self.source.position} and target at {self.target.position} overlap")
        capacity = self.bed_capacity()
        if self.n_balls > capacity:
            raise TwinConfigError(
                f"n_balls={self.n_balls} does not fit in the source container (about {capacity} of radius "
                f"{self.ball_radius} m fit): use fewer or smaller balls or a bigger container"
            )
        if self.camera.width < 16 or self.camera.height < 16:
            raise TwinConfigError(f"camera {self.camera.width}x{self.camera.height}: at least 16x16 pixels")
        if self.physics.timestep <= 0:
            raise TwinConfigError(f"physics.timestep={self.physics.timestep}: must be > 0 s")
        if self.operator not in ("human", "robot"):
            raise TwinConfigError(f"operator={self.operator!r}: choose 'human' or 'robot'")
        return self

    def bed_capacity(self) -> int:
        """How many balls the initial lattice can hold in the source container (filled up to its rim)."""
        pitch = 2.0 * self.ball_radius * 1.05
        nx, ny, nz = (int((s - 2 * self.ball_radius) // pitch) + 1 for s in self.source.inner_size)
        # the lattice may stack above the rim while dropping: allow three rim heights of drop column
        return max(nx, 0) * max(ny, 0) * max(nz, 0) * 3

    def randomized(self, seed: int, *, container_shift: float = 0.03, ball_range: tuple[int, int] | None = None) -> TwinConfig:
        """A copy with container positions shifted by up to `container_shift` m (uniform) and, optionally, the
        ball count drawn from `ball_range`; deterministic in `seed`."""
        rng = np.random.default_rng(seed)
        def shifted(box: ContainerConfig) -> ContainerConfig:
            xy = np.add(box.position, rng.uniform(-container_shift, container_shift, 2))
            return dataclasses.replace(box, position=(round(float(xy[0]), 6), round(float(xy[1]), 6)))

        src, tgt = shifted(self.source), shifted(self.target)
        n_balls = self.n_balls if ball_range is None else int(rng.integers(ball_range[0], ball_range[1] + 1))
        return self.replace(source=src, target=tgt, n_balls=n_balls, seed=seed)


def _boxes_overlap(a: ContainerConfig, b: ContainerConfig) -> bool:
    ea, eb = a.outer_half_extent, b.outer_half_extent
    return all(abs(a.position[i] - b.position[i]) < ea[i] + eb[i] for i in (0, 1))


DEFAULT_CONFIG = TwinConfig()


def source_bed_site(cfg: TwinConfig, source_dimensions: dict, surface_z: float | None = None):
    """Where the twin's ball bed is, as RFT calibration drags need it (`rft.calibration.BedSite`): the source
    container's inner-floor centre where `cfg` places it, its inner size from the object database's
    `source_dimensions`, and the surface height when known (None: the drags find it by touch). The twin stands in
    for the cell here: on a robot this comes from perception."""
    from ..rft.calibration import BedSite

    return BedSite((cfg.source.position[0], cfg.source.position[1], cfg.source.wall),
                   source_dimensions["inner_length"], source_dimensions["inner_width"], surface_z)


# ------------------------------------------------------------------------------------------ as JSON (replay)
_NESTED = {"source": ContainerConfig, "target": ContainerConfig, "scoop": ScoopConfig, "camera": CameraConfig,
           "physics": PhysicsConfig}


def config_to_dict(cfg: TwinConfig) -> dict:
    """The config as plain JSON values: what a rollout dataset stores so that its episodes can be re-run on the same
    twin from the dataset alone (`oneshot replay`)."""
    return dataclasses.asdict(cfg)


def config_from_dict(data: dict) -> TwinConfig:
    """The inverse of `config_to_dict` (lists back to tuples); a key this version does not know is refused, so a
    dataset from another twin is not replayed on this one as if it were."""
    def build(cls, values: dict, where: str):
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise TwinConfigError(f"twin config {where}: unknown setting(s) {', '.join(unknown)} (from another "
                                  "version of the twin?)")
        kwargs = {}
        for name, value in values.items():
            nested = _NESTED.get(name) if cls is TwinConfig else None
            if nested is not None:
                kwargs[name] = build(nested, value, f"{where}.{name}" if where else name)
            else:
                kwargs[name] = tuple(value) if isinstance(value, list) else value
        return cls(**kwargs)

    if not isinstance(data, dict):
        raise TwinConfigError(f"twin config: expected a mapping, got {type(data).__name__}")
    return build(TwinConfig, data, "")
