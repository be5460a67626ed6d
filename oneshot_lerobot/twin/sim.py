"""`TwinSim`: one compiled cell with its state, reset, sensors, RGB-D camera and ground truth.

Both the human demonstrator and the robot environment stand on this class; neither calls MuJoCo for anything
this class already answers. Ground truth (`ground_truth()`) is for evaluation and the recorder's `/tf` and
`/demo/phase` topics only: inference never reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bed import ball_positions, ball_speeds, inside_box, place_bed, settle
from .config import GRAVITY, TwinConfig
from .scene import build_model

SPILL_HEIGHT_BALLS = 2.5  # a ball outside every container lower than this many diameters has landed: spilled
SCOOP_HEAP_BALLS = 2.0  # balls heaped up to this many diameters above the scoop's rim still count as scooped
DEPTH_INVALID = 0  # what a Kinect writes where it measured nothing
MM_PER_M = 1000.0


@dataclass(frozen=True)
class MassReport:
    """Ground-truth masses in kg (counted from ball positions)."""

    source: float
    target: float
    scoop: float
    spilled: float
    in_flight: float

    def as_dict(self) -> dict[str, float]:
        return {"source": self.source, "target": self.target, "scoop": self.scoop, "spilled": self.spilled,
                "in_flight": self.in_flight}


MODEL_CACHE_SIZE = 4  # compiled models kept per process (one per ball count and scene a worker has seen)
_MODELS: dict[str, tuple] = {}


def compiled_model(cfg: TwinConfig):
    """`build_model(cfg)`, compiled once per process and shared (nothing changes a model after compilation): a
    worker running many episodes of one scene pays for the MjSpec compilation once. The containers are mocap bodies
    placed at reset, so their positions do not change the model; the key is the config's repr (frozen, exact)."""
    key = repr(cfg)
    hit = _MODELS.pop(key, None)
    if hit is None:
        hit = build_model(cfg)
        while len(_MODELS) >= MODEL_CACHE_SIZE:
            _MODELS.pop(next(iter(_MODELS)))
    _MODELS[key] = hit  # most recently used last
    return hit


class TwinSim:
    """The cell for one config. `reset(seed)` rebuilds the bed (containers stay where the config puts them).

    `shared_model=True` takes the compiled model from the per-process cache (`compiled_model`) instead of compiling
    its own; the data (the state) is always this sim's own. `renders` counts camera frames rendered (RGB or RGB-D:
    one each), what a caller checks to know the camera ran only when someone needed a picture."""

    def __init__(self, cfg: TwinConfig, *, shared_model: bool = False) -> None:
        import mujoco

        self.cfg = cfg.validate()
        self.model, self.index = compiled_model(self.cfg) if shared_model else build_model(cfg)
        self.data = mujoco.MjData(self.model)
        self.renders = 0
        self._renderer = None
        self._quat = np.zeros(4)
        self.phase = "idle"
        geo = self.index.scoop_geometry
        heap = SCOOP_HEAP_BALLS * 2 * cfg.ball_radius
        self._scoop_half = geo.bowl_half + np.array([0.0, 0.0, heap / 2.0])
        self._source_half = np.array(cfg.source.inner_size) / 2.0
        self._target_half = np.array(cfg.target.inner_size) / 2.0

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    def reset(self, seed: int, *, hold=None) -> float:
        """Fresh state: containers at their configured poses, the bed dropped and settled. `hold` is called
        before each settling step (the robot holds its pose with it). Returns the settled time (s); the clock
        is then restarted at 0 so episodes start at t = 0."""
        import mujoco

        mujoco.mj_resetData(self.model, self.data)
        ix = self.index
        self.data.mocap_pos[ix.source_mocap, :2] = self.cfg.source.position
        self.data.mocap_pos[ix.target_mocap, :2] = self.cfg.target.position
        rng = np.random.default_rng(seed)
        if hold is not None:
            hold(initial=True)
        mujoco.mj_forward(self.model, self.data)
        place_bed(self.model, self.data, self.cfg, ix, rng)
        mujoco.mj_forward(self.model, self.data)
        settled = settle(self.model, self.data, self.cfg, ix, before_step=hold)
        self.data.time = 0.0
        self.phase = "idle"
        return settled

    # ------------------------------------------------------------------ poses
    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """(position, quaternion w x y z) of a body in the world."""
        return self.data.xpos[body].copy(), self.data.xquat[body].copy()

    def site_pose(self, site: int) -> tuple[np.ndarray, np.ndarray]:
        import mujoco

        mujoco.mju_mat2Quat(self._quat, self.data.site_xmat[site])
        return self.data.site_xpos[site].copy(), self._quat.copy()

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.site_pose(self.index.tcp_site)

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose of the camera's optical frame (ROS convention: z forward, x right, y down)."""
        cam = self.index.camera
        pos = self.data.cam_xpos[cam].copy()
        mat = self.data.cam_xmat[cam].reshape(3, 3)
        optical = mat @ np.diag([1.0, -1.0, -1.0])  # MuJoCo cameras look along -z with y up
        import mujoco

        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, optical.reshape(-1).copy())
        return pos, quat

    # ------------------------------------------------------------------ sensors
    def wrench(self) -> np.ndarray:
        """Wrist F/T reading (fx fy fz tx ty tz) in the sensor (ft_site) frame, N and N m."""
        d, ix = self.data.sensordata, self.index
        return np.concatenate([d[ix.force_adr : ix.force_adr + 3], d[ix.torque_adr : ix.torque_adr + 3]])

    def ft_rotation(self) -> np.ndarray:
        """World-from-sensor rotation matrix of the F/T site."""
        return self.data.site_xmat[self.index.ft_site].reshape(3, 3).copy()

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position rad, velocity rad/s, effort N m) of the arm's joints; empty for the human operator."""
        ix = self.index
        return (self.data.qpos[ix.arm_qpos].copy(), self.data.qvel[ix.arm_dof].copy(),
                self.data.ctrl[ix.arm_actuators].copy() if len(ix.arm_actuators) else np.zeros(0))

    # ------------------------------------------------------------------ ground truth
    def ball_positions(self) -> np.ndarray:
        return ball_positions(self.index, self.data.qpos)

    def max_ball_speed(self) -> float:
        return float(ball_speeds(self.index, self.data.qvel).max())

    def ball_regions(self) -> dict[str, np.ndarray]:
        """Boolean masks over balls: in source, target, scoop, spilled (landed elsewhere), in flight."""
        p = self.ball_positions()
        ix = self.index
        r = self.cfg.ball_radius
        src = inside_box(p, self.data.xpos[ix.source_body], self.data.xmat[ix.source_body].reshape(3, 3),
                         self._source_half, lo_z=-r)
        tgt = inside_box(p, self.data.xpos[ix.target_body], self.data.xmat[ix.target_body].reshape(3, 3),
                         self._target_half, lo_z=-r)
        tcp_pos = self.data.site_xpos[ix.tcp_site]
        tcp_rot = self.data.site_xmat[ix.tcp_site].reshape(3, 3)
        scp = inside_box(p, tcp_pos, tcp_rot, self._scoop_half, lo_z=-r) & ~src & ~tgt
        rest = ~(src | tgt | scp)
        landed = p[:, 2] < SPILL_HEIGHT_BALLS * 2 * r
        return {"source": src, "target": tgt, "scoop": scp, "spilled": rest & landed, "in_flight": rest & ~landed}

    def masses(self) -> MassReport:
        m = self.cfg.ball_mass
        regions = self.ball_regions()
        return MassReport(**{k: float(v.sum()) * m for k, v in regions.items()})

    def scoop_contacts(self) -> dict[str, int]:
        """Number of active contacts of the scoop with balls and with the containers (ground truth)."""
        d = self.data
        n = d.ncon
        if n == 0:
            return {"balls": 0, "containers": 0}
        geoms = d.contact.geom[:n]
        scoop = np.isin(geoms, self.index.scoop_geoms)
        touching = scoop.any(axis=1)
        other = np.where(scoop[:, 0], geoms[:, 1], geoms[:, 0])[touching]
        balls = np.isin(other, self.index.ball_geoms)
        return {"balls": int(balls.sum()), "containers": int((~balls).sum())}

    def ground_truth(self) -> dict:
        """Everything evaluation may want at this instant; never an input to inference."""
        ix = self.index
        tcp = self.tcp_pose()
        return {
            "time": self.time,
            "phase": self.phase,
            "tcp_pose": np.concatenate(tcp),
            "scoop_pose": np.concatenate(self.body_pose(ix.scoop_body)),
            "source_pose": np.concatenate(self.body_pose(ix.source_body)),
            "target_pose": np.concatenate(self.body_pose(ix.target_body)),
            "mass": self.masses().as_dict(),
            "contacts": self.scoop_contacts(),
        }

    # ------------------------------------------------------------------ camera
    def render_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        """RGB (H, W, 3) uint8 and depth (H, W) uint16 in mm (0 = no reading) from the Kinect-like camera."""
        renderer = self._ensure_renderer()
        self.renders += 1
        renderer.update_scene(self.data, camera=self.index.camera)
        renderer.disable_depth_rendering()
        rgb = renderer.render().copy()
        renderer.enable_depth_rendering()
        depth_m = renderer.render()
        renderer.disable_depth_rendering()
        cam = self.cfg.camera
        valid = (depth_m >= cam.depth_min) & (depth_m <= cam.depth_max)
        depth_mm = np.where(valid, np.rint(depth_m * MM_PER_M), DEPTH_INVALID).astype(np.uint16)
        return rgb, depth_mm

    def render_rgb(self) -> np.ndarray:
        """The RGB image alone (what a video needs): the same pixels as `render_rgbd()[0]` of the same state."""
        renderer = self._ensure_renderer()
        self.renders += 1
        renderer.update_scene(self.data, camera=self.index.camera)
        return renderer.render().copy()

    def _ensure_renderer(self):
        if self._renderer is None:
            from .rendering import make_renderer

            self._renderer = make_renderer(self.model, height=self.cfg.camera.height, width=self.cfg.camera.width)
        return self._renderer

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def tool_weight_world(tool_mass: float) -> np.ndarray:
    """The tool's weight as a world-frame force vector (N)."""
    return np.array([0.0, 0.0, -tool_mass * GRAVITY])
