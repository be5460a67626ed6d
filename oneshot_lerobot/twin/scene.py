"""Build the scooping cell with `mujoco.MjSpec` from a `TwinConfig`.

The scene is a pure function of the config: table, a source container holding a bed of steel balls, a target
container, a scoop (held either by a free-floating human hand driven through a weld, or by Baxter's right arm),
a wrist force/torque sensor between hand and scoop, and a Kinect-like camera above the table. Containers are
mocap bodies so an environment can move them at reset without recompiling. `SceneIndex` holds the ids that the
rest of the twin needs, so that no other module looks names up in a hot loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..constants import CAMERA, CAMERA_HEIGHT, CAMERA_WIDTH
from ..geometry import look_at_quat
from .config import ContainerConfig, ScoopConfig, TwinConfig
from .markers import (
    QUIET_ZONE_FRACTION,
    SCOOP_BACK_MARKER_ID,
    SCOOP_MARKER_ID,
    SOURCE_MARKER_ID,
    TARGET_MARKER_ID,
    MarkerPlacement,
    marker_texture_rgb,
)

TABLE_THICKNESS = 0.03  # m
MARKER_PLATE_THICKNESS = 0.001  # m, half-thickness of a printed marker plate
CONTAINER_MARKER_SIZE = 0.045  # m, black square side
SCOOP_MARKER_SIZE = 0.03  # m
SCOOP_BACK_MARKER_SIZE = 0.032  # m, on the flag behind the bowl
SCOOP_BACK_MARKER_OFFSET = 0.032  # m to the camera side of the handle, which would otherwise cross the marker
HANDLE_RADIUS = 0.007  # m
SCOOP_MARKER_ALONG_HANDLE = 0.55  # fraction of the handle from the grip to the bowl
BALL_CONTACT_SOLREF = (0.005, 1.0)  # s, damping ratio: stiff enough that 4 g balls do not sink into walls
HAND_KP_LINEAR = 3000.0  # N/m, a firm grip on the path
HAND_KP_ANGULAR = 60.0  # N m/rad
HAND_MAX_FORCE = 80.0  # N, about what a person pushes a scoop through a bed with
HAND_MAX_TORQUE = 4.0  # N m
HAND_MASS = 1.6  # kg, hand + forearm + scoop as the slides see it
HAND_INERTIA = 0.01  # kg m^2 about the TCP, for the hinge servo damping
HAND_JOINT_DAMPING = 2.0  # N s/m
HAND_ARMATURE = 0.05
SPHERE_SLICES_FAST = 8  # low sphere tessellation keeps CPU rendering of hundreds of balls cheap
SPHERE_STACKS_FAST = 6

# collision bitmasks: balls collide with everything solid; solid props collide with balls only
BALL_GROUP = 1
PROP_GROUP = 2
TOOL_GROUP = 4  # the scoop's bowl: it touches balls, the table and the containers (not itself or the arm)
HANDLE_GROUP = PROP_GROUP  # the handle touches balls only: at the end of the drag this scoop's flat handle would
# cross the source's back wall (a known limit of the twin's scoop geometry, see the README)

COLORS = {
    "table": (0.62, 0.52, 0.40, 1.0),
    "source": (0.20, 0.35, 0.75, 1.0),
    "target": (0.25, 0.60, 0.30, 1.0),
    "scoop": (0.90, 0.45, 0.10, 1.0),
    "ball": (0.75, 0.75, 0.78, 1.0),
    "skin": (0.85, 0.66, 0.55, 1.0),
    "arm": (0.55, 0.10, 0.10, 1.0),
}


@dataclass(frozen=True)
class ScoopGeometry:
    """Where things are in the scoop frame (origin at the grip, x towards the lip, z up out of the bowl)."""

    tcp: np.ndarray  # (3,) bowl floor centre, top surface
    bowl_half: np.ndarray  # (3,) half extents of the bowl's inner volume (length, width, height)
    handle_end: np.ndarray  # (3,) where the handle meets the back wall

    @staticmethod
    def of(cfg: ScoopConfig) -> ScoopGeometry:
        back_offset = cfg.handle_length * np.array([math.cos(cfg.handle_rise), 0.0, -math.sin(cfg.handle_rise)])
        handle_end = back_offset
        tcp = handle_end + np.array([cfg.wall + cfg.bowl_length / 2.0, 0.0, -cfg.wall_height])
        bowl_half = np.array([cfg.bowl_length / 2.0, cfg.bowl_width / 2.0, cfg.wall_height / 2.0])
        return ScoopGeometry(tcp=tcp, bowl_half=bowl_half, handle_end=handle_end)


@dataclass
class SceneIndex:
    """Ids into a compiled model, resolved once."""

    n_balls: int
    ball_body0: int
    ball_qpos0: int
    ball_dof0: int
    ball_geoms: np.ndarray
    source_mocap: int
    target_mocap: int
    source_body: int
    target_body: int
    scoop_body: int
    scoop_geoms: np.ndarray
    tcp_site: int
    ft_site: int
    force_adr: int
    torque_adr: int
    camera: int
    hand_qpos: np.ndarray  # (6,) qpos addresses of the human hand's x y z yaw pitch roll, empty for the robot
    hand_actuators: np.ndarray  # (6,) its servos
    hand_body: int  # the body the scoop hangs from (free human hand or Baxter's right_hand)
    arm_qpos: np.ndarray  # (7,) qpos addresses of s0..w2, empty for the human operator
    arm_dof: np.ndarray
    arm_actuators: np.ndarray
    scoop_geometry: ScoopGeometry
    markers: tuple[MarkerPlacement, ...]


def build_spec(cfg: TwinConfig):
    """The MjSpec of the cell for `cfg` (validated first), e.g. to save it as MJCF with `spec.to_xml()`."""
    return _build(cfg)[0]


def _build(cfg: TwinConfig):
    """(spec, scoop geometry, marker placements) for `cfg`."""
    import mujoco

    cfg.validate()
    spec = mujoco.MjSpec()
    spec.modelname = "oneshot_scooping_cell"
    _set_options(spec, cfg)
    _add_materials(spec, cfg)
    world = spec.worldbody
    world.add_light(name="sun", pos=[0.0, 0.0, 2.0], dir=[0.0, 0.1, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                    diffuse=[0.6, 0.6, 0.6], castshadow=0)
    hx, hy = cfg.table_size[0] / 2.0, cfg.table_size[1] / 2.0
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, TABLE_THICKNESS / 2.0],
                   pos=[0.0, 0.0, -TABLE_THICKNESS / 2.0], material="table_mat",
                   contype=PROP_GROUP, conaffinity=BALL_GROUP | TOOL_GROUP,
                   friction=[cfg.physics.wall_friction, 0.005, 0.0001])
    markers: list[MarkerPlacement] = []
    markers.append(_add_container(spec, "source", cfg.source, SOURCE_MARKER_ID, cfg))
    markers.append(_add_container(spec, "target", cfg.target, TARGET_MARKER_ID, cfg))
    geometry = ScoopGeometry.of(cfg.scoop)
    if cfg.operator == "human":
        scoop_parent = _add_human_hand(spec, cfg)
        scoop_pos, scoop_quat = list(-geometry.tcp), [1.0, 0.0, 0.0, 0.0]
    else:
        from .baxter import add_baxter_right_arm

        if cfg.arm_mjcf:
            scoop_parent = _attach_user_arm(spec, cfg)
        else:
            scoop_parent = add_baxter_right_arm(spec, world, cfg.robot_base, material="arm_mat")
        scoop_pos, scoop_quat = [0.0, 0.0, ROBOT_GRIP_DEPTH], ROBOT_GRIP_QUAT
    markers.extend(_add_scoop(spec, scoop_parent, scoop_pos, scoop_quat, cfg, geometry))
    _add_balls(spec, cfg)
    _add_camera(spec, cfg)
    spec.add_sensor(name="wrist_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="ft_site")
    spec.add_sensor(name="wrist_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="ft_site")
    return spec, geometry, tuple(markers)


def build_model(cfg: TwinConfig):
    """Compile the cell: returns (MjModel, SceneIndex)."""
    import warnings

    spec, geometry, markers = _build(cfg)
    with warnings.catch_warnings():  # an attached user arm warns about its (deliberately) empty name prefix
        warnings.simplefilter("ignore")
        model = spec.compile()
    return model, index_model(model, cfg, geometry, markers)


def index_model(model, cfg: TwinConfig, geometry: ScoopGeometry, markers: tuple[MarkerPlacement, ...]) -> SceneIndex:
    import mujoco

    def body(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

    ball0 = body("ball_0")
    ball_joint0 = model.body_jntadr[ball0]
    n = cfg.n_balls
    ball_geoms = np.array([model.body_geomadr[ball0 + i] for i in range(n)])
    scoop = body("scoop")
    scoop_geoms = np.flatnonzero((model.geom_bodyid == scoop) & (model.geom_contype != 0))
    force_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "wrist_force")
    torque_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "wrist_torque")
    if cfg.operator == "robot":
        from .baxter import JOINT_NAMES

        jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in JOINT_NAMES]
        arm_qpos = model.jnt_qposadr[jids].copy()
        arm_dof = model.jnt_dofadr[jids].copy()
        if min(jids) < 0:
            raise ValueError(f"the arm has no joints named {', '.join(JOINT_NAMES)} (found: "
                             f"{[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]})")
        # the motor of each joint, found by its transmission (a user's MJCF need not name its actuators)
        by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)
                    if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
        missing = [name for name, j in zip(JOINT_NAMES, jids) if j not in by_joint]
        if missing:
            raise ValueError(f"the arm's joints {missing} have no actuator: each needs a torque motor")
        arm_act = np.array([by_joint[j] for j in jids])
        hand_qpos = hand_act = np.zeros(0, dtype=int)
        hand_body = model.body_parentid[scoop]
    else:
        arm_qpos = arm_dof = arm_act = np.zeros(0, dtype=int)
        names = ("x", "y", "z", "yaw", "pitch", "roll")
        hand_qpos = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"hand_{n}")] for n in names])
        hand_act = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"hand_{n}_servo") for n in names])
        hand_body = body("human_hand")
    return SceneIndex(
        n_balls=n,
        ball_body0=ball0,
        ball_qpos0=int(model.jnt_qposadr[ball_joint0]),
        ball_dof0=int(model.jnt_dofadr[ball_joint0]),
        ball_geoms=ball_geoms,
        source_mocap=int(model.body_mocapid[body("source")]),
        target_mocap=int(model.body_mocapid[body("target")]),
        source_body=body("source"),
        target_body=body("target"),
        scoop_body=scoop,
        scoop_geoms=scoop_geoms,
        tcp_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "scoop_tcp"),
        ft_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ft_site"),
        force_adr=int(model.sensor_adr[force_id]),
        torque_adr=int(model.sensor_adr[torque_id]),
        camera=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA),
        hand_qpos=hand_qpos,
        hand_actuators=hand_act,
        hand_body=int(hand_body),
        arm_qpos=arm_qpos,
        arm_dof=arm_dof,
        arm_actuators=arm_act,
        scoop_geometry=geometry,
        markers=markers,
    )


def _set_options(spec, cfg: TwinConfig) -> None:
    import mujoco

    spec.compiler.degree = False  # every angle in this package is in radians (MJCF's default is degrees)
    opt = spec.option
    opt.timestep = cfg.physics.timestep
    opt.solver = mujoco.mjtSolver.mjSOL_CG
    opt.iterations = cfg.physics.iterations
    opt.ls_iterations = cfg.physics.ls_iterations
    opt.tolerance = cfg.physics.tolerance
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # 3 rows per contact instead of 4: ~20% faster on a bed, same physics
    opt.gravity = [0.0, 0.0, -9.81]
    vis = spec.visual
    vis.quality.shadowsize = 0  # the default 4096 shadow map costs ~10x on a CPU renderer
    if cfg.render_quality == "fast":
        vis.quality.numslices = SPHERE_SLICES_FAST
        vis.quality.numstacks = SPHERE_STACKS_FAST
    vis.global_.offwidth = max(cfg.camera.width, CAMERA_WIDTH)
    vis.global_.offheight = max(cfg.camera.height, CAMERA_HEIGHT)
    vis.map.znear = 0.01
    vis.map.zfar = 50.0


def _add_materials(spec, cfg: TwinConfig) -> None:
    import mujoco

    for name, rgba in COLORS.items():
        spec.add_material(name=f"{name}_mat", rgba=list(rgba), specular=0.2, shininess=0.3)
    if not cfg.markers:
        return
    for marker_id in (SCOOP_MARKER_ID, SCOOP_BACK_MARKER_ID, SOURCE_MARKER_ID, TARGET_MARKER_ID):
        rgb = marker_texture_rgb(marker_id)
        tex = spec.add_texture(name=f"aruco_{marker_id}", type=mujoco.mjtTexture.mjTEXTURE_2D,
                               width=rgb.shape[1], height=rgb.shape[0], nchannel=3)
        tex.data = rgb.tobytes()
        mat = spec.add_material(name=f"aruco_{marker_id}_mat", specular=0.0, shininess=0.0)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"aruco_{marker_id}"


def _add_container(spec, name: str, box: ContainerConfig, marker_id: int, cfg: TwinConfig) -> MarkerPlacement:
    """An open box as a mocap body whose frame is the centre of its inner floor (z on the floor's top face)."""
    import mujoco

    lx, ly, lz = box.inner_size
    w = box.wall
    body = spec.worldbody.add_body(name=name, mocap=True, pos=[box.position[0], box.position[1], w])
    common = dict(type=mujoco.mjtGeom.mjGEOM_BOX, material=f"{name}_mat", contype=PROP_GROUP,
                  conaffinity=BALL_GROUP | TOOL_GROUP,
                  friction=[cfg.physics.wall_friction, 0.005, 0.0001], solref=list(BALL_CONTACT_SOLREF))
    body.add_geom(name=f"{name}_floor", size=[lx / 2 + w, ly / 2 + w, w / 2], pos=[0, 0, -w / 2], **common)
    for sx in (-1, 1):
        body.add_geom(name=f"{name}_wall_x{'+' if sx > 0 else '-'}", size=[w / 2, ly / 2 + w, lz / 2],
                      pos=[sx * (lx / 2 + w / 2), 0, lz / 2], **common)
    for sy in (-1, 1):
        body.add_geom(name=f"{name}_wall_y{'+' if sy > 0 else '-'}", size=[lx / 2, w / 2, lz / 2],
                      pos=[0, sy * (ly / 2 + w / 2), lz / 2], **common)
    placement = MarkerPlacement(
        marker_id=marker_id,
        object_name=name,
        size=CONTAINER_MARKER_SIZE,
        position=(lx / 2 + w + CONTAINER_MARKER_SIZE * 0.75, 0.0, lz + MARKER_PLATE_THICKNESS),
        quat_wxyz=(1.0, 0.0, 0.0, 0.0),
    )
    _add_marker_plate(body, placement, cfg, tab_rgba=COLORS[name])
    return placement


def _add_marker_plate(body, placement: MarkerPlacement, cfg: TwinConfig, tab_rgba) -> None:
    import mujoco

    half = placement.plate_size / 2.0
    material = f"aruco_{placement.marker_id}_mat" if cfg.markers else ""
    body.add_geom(name=f"marker_{placement.marker_id}", type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[half, half, MARKER_PLATE_THICKNESS], pos=list(placement.position),
                  quat=list(placement.quat_wxyz), material=material, rgba=[1, 1, 1, 1] if material else list(tab_rgba),
                  contype=0, conaffinity=0, mass=0.0)


def _add_human_hand(spec, cfg: TwinConfig):
    """A person's hand as a body with x, y, z slides and yaw, pitch, roll hinges at the scoop's TCP, each driven
    by a force-limited position servo: the hand follows its path like a person's, yet gives way (rather than
    crushing balls and blowing the solver up) when the bed resists more than a person would push."""
    import mujoco

    hand = spec.worldbody.add_body(name="human_hand", gravcomp=1.0)
    for axis_name, axis in zip(("x", "y", "z"), np.eye(3)):
        hand.add_joint(name=f"hand_{axis_name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(axis),
                       damping=HAND_JOINT_DAMPING, armature=HAND_ARMATURE)
    for axis_name, axis in (("yaw", [0, 0, 1]), ("pitch", [0, 1, 0]), ("roll", [1, 0, 0])):
        hand.add_joint(name=f"hand_{axis_name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis,
                       damping=HAND_JOINT_DAMPING * 0.01, armature=HAND_ARMATURE * 0.01)
    geo = ScoopGeometry.of(cfg.scoop)
    grip = -geo.tcp
    hand.add_geom(name="fist", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[0.045, 0.04, 0.03],
                  pos=list(grip + [-0.03, 0.0, 0.02]), contype=0, conaffinity=0, material="skin_mat", mass=0.4)
    hand.add_geom(name="forearm", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*(grip + [-0.06, 0, 0.03]),
                  *(grip + [-0.26, 0, 0.14])], size=[0.03, 0, 0], contype=0, conaffinity=0, material="skin_mat", mass=1.0)
    for name, kp, force in (("x", HAND_KP_LINEAR, HAND_MAX_FORCE), ("y", HAND_KP_LINEAR, HAND_MAX_FORCE),
                            ("z", HAND_KP_LINEAR, HAND_MAX_FORCE), ("yaw", HAND_KP_ANGULAR, HAND_MAX_TORQUE),
                            ("pitch", HAND_KP_ANGULAR, HAND_MAX_TORQUE), ("roll", HAND_KP_ANGULAR, HAND_MAX_TORQUE)):
        kv = 2.0 * math.sqrt(kp * (HAND_MASS if name in "xyz" else HAND_INERTIA))
        spec.add_actuator(name=f"hand_{name}_servo", target=f"hand_{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[kp] + [0] * 9,
                          biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0, -kp, -kv] + [0] * 7,
                          forcerange=[-force, force], forcelimited=True)
    return hand


# The robot holds the handle in a power grasp from the scoop's right side: the hand's approach axis (z, the last
# joint's axis) is the scoop's pitch axis (y). Pitching the scoop to pour is then a turn of the last wrist joint
# (+-3 rad on Baxter) instead of bending the wrist back towards the robot, which Baxter cannot do over a container.
ROBOT_GRIP_DEPTH = 0.08  # m from the flange to the handle's axis, along the approach axis
ROBOT_GRIP_QUAT = [math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0]  # scoop axes in the hand frame: x=x, y=z, z=-y


def _add_scoop(spec, parent, pos, quat, cfg: TwinConfig, geo: ScoopGeometry) -> list[MarkerPlacement]:
    import mujoco

    sc = cfg.scoop
    body = parent.add_body(name="scoop", pos=pos, quat=quat, gravcomp=1.0 if cfg.operator == "human" else 0.0)
    body.add_site(name="ft_site", size=[0.006, 0.006, 0.006], rgba=[0.1, 0.1, 0.1, 1])
    body.add_site(name="scoop_tcp", pos=list(geo.tcp), size=[0.004, 0.004, 0.004], rgba=[1, 0, 0, 0])
    common = dict(type=mujoco.mjtGeom.mjGEOM_BOX, material="scoop_mat", contype=TOOL_GROUP, conaffinity=BALL_GROUP,
                  friction=[cfg.physics.wall_friction, 0.005, 0.0001], solref=list(BALL_CONTACT_SOLREF))
    # geoms get their mass from density so the bowl's share of sc.mass sits where the metal is
    parts = [
        ("scoop_floor", [sc.bowl_length / 2, sc.bowl_width / 2 + sc.wall, sc.wall / 2], geo.tcp + [0, 0, -sc.wall / 2]),
        ("scoop_back", [sc.wall / 2, sc.bowl_width / 2 + sc.wall, sc.wall_height / 2 + sc.wall / 2],
         geo.tcp + [-(sc.bowl_length / 2 + sc.wall / 2), 0, sc.wall_height / 2 - sc.wall / 2]),
    ]
    for sy in (-1, 1):
        parts.append((f"scoop_side_{'l' if sy > 0 else 'r'}", [sc.bowl_length / 2, sc.wall / 2, sc.wall_height / 2],
                      geo.tcp + [0, sy * (sc.bowl_width / 2 + sc.wall / 2), sc.wall_height / 2]))
    volume = sum(8 * np.prod(size) for _, size, _ in parts)
    handle_volume = math.pi * HANDLE_RADIUS**2 * sc.handle_length
    density = sc.mass / (volume + handle_volume)
    for name, size, p in parts:
        body.add_geom(name=name, size=list(size), pos=list(np.asarray(p, dtype=float)), density=density, **common)
    body.add_geom(name="scoop_handle", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *geo.handle_end],
                  size=[HANDLE_RADIUS, 0, 0], material="scoop_mat", contype=HANDLE_GROUP, conaffinity=BALL_GROUP,
                  density=density)
    r = sc.handle_rise
    along = SCOOP_MARKER_ALONG_HANDLE * geo.handle_end
    normal = np.array([math.sin(r), 0.0, math.cos(r)])
    placement = MarkerPlacement(
        marker_id=SCOOP_MARKER_ID,
        object_name="scoop",
        size=SCOOP_MARKER_SIZE,
        position=tuple(float(v) for v in along + normal * (HANDLE_RADIUS + MARKER_PLATE_THICKNESS)),
        quat_wxyz=(math.cos(r / 2), 0.0, math.sin(r / 2), 0.0),
    )
    _add_marker_plate(body, placement, cfg, tab_rgba=COLORS["scoop"])
    # a second marker on a flag behind the bowl, facing back (-x): the handle's marker turns away from the camera
    # when the scoop pitches nose-down to pour, and this one turns towards it
    plate = SCOOP_BACK_MARKER_SIZE * (1.0 + 2.0 * QUIET_ZONE_FRACTION)
    back = MarkerPlacement(
        marker_id=SCOOP_BACK_MARKER_ID,
        object_name="scoop",
        size=SCOOP_BACK_MARKER_SIZE,
        position=(float(geo.tcp[0] - sc.bowl_length / 2 - sc.wall - MARKER_PLATE_THICKNESS), -SCOOP_BACK_MARKER_OFFSET,
                  float(geo.tcp[2] - sc.wall + plate / 2)),
        quat_wxyz=(math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0),
    )
    _add_marker_plate(body, back, cfg, tab_rgba=COLORS["scoop"])
    return [placement, back]


def _add_balls(spec, cfg: TwinConfig) -> None:
    """Balls are free bodies, placed later by `twin.bed.place_bed` (the spec position is only a default)."""
    import mujoco

    for i in range(cfg.n_balls):
        b = spec.worldbody.add_body(name=f"ball_{i}", pos=[0.0, 0.0, 0.5 + i * 0.02])
        b.add_freejoint(name=f"ball_{i}_free")
        b.add_geom(name=f"ball_{i}_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[cfg.ball_radius, 0, 0],
                   density=cfg.ball_density, material="ball_mat", contype=BALL_GROUP, conaffinity=BALL_GROUP | PROP_GROUP,
                   friction=[cfg.physics.ball_friction, 0.005, 0.0001], solref=list(BALL_CONTACT_SOLREF), condim=3)


def _add_camera(spec, cfg: TwinConfig) -> None:
    cam = cfg.camera
    spec.worldbody.add_camera(name=CAMERA, pos=list(cam.position), quat=list(look_at_quat(cam.position, cam.look_at)),
                              fovy=cam.fovy_deg)


def _attach_user_arm(spec, cfg: TwinConfig):
    """Attach another arm's MJCF (e.g. a user's Baxter or Sawyer) at the robot base; the scoop hangs from the
    body that carries `cfg.arm_ee_site`. Its actuators must be torque motors on joints named s0..w2 or the env's
    controller cannot drive it."""
    import warnings

    import mujoco

    arm = mujoco.MjSpec.from_file(cfg.arm_mjcf)
    frame = spec.worldbody.add_frame(pos=list(cfg.robot_base))
    with warnings.catch_warnings():  # names are kept as they are (s0..w2 must stay findable): no prefix
        warnings.simplefilter("ignore")
        frame.attach_body(arm.worldbody.first_body(), "", "")
    site = spec.site(cfg.arm_ee_site)
    if site is None:
        raise ValueError(f"{cfg.arm_mjcf}: no site named {cfg.arm_ee_site!r} to hang the scoop from")
    return site.parent
