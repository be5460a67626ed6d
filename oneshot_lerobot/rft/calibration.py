"""Calibration of the RFT laws by the robot itself: straight drags through the bed, read with the wrist F/T.

What the robot does (`calibrate`), through a gymnasium env of the cell passed in (the twin's `make_env(...)`
today, a real-robot bridge tomorrow; actions are TCP pose targets with a zero wrench, observations `agent_pos`):

1. for each drag (an attack angle = the tool's nose-down pitch, and a depth of the tool's lowest corner below the
   surface): reset the env (a fresh bed), move the scoop over the back of the source container at that pitch,
   hold it still and **tare** the F/T (the tool's weight in the world frame), lower it straight down to the depth,
   then drag it straight along the container's x axis (lip first) at DRAG_SPEED, recording the TCP pose and the
   F/T;
2. the bed's resistance on the tool is `tare - R F_sensor` (world frame; the F/T site has the TCP's orientation);
   a drag's **mean drag force** is the mean of its component against the motion over the steady middle of the drag
   (DRAG_WINDOW);
3. each law's constants are fitted by least squares (`scipy.optimize.least_squares`) to the mean drag forces, the
   model evaluated at the *measured* TCP poses of each drag: Li et al. 2013: the material factor zeta; the paper's
   form: k and the angle shape C, tan(gamma0); both laws also fit a surface offset (how far RFT's effective free
   surface lies above the measured one; a bed of 1 cm balls has no sharp surface);
4. fit, data (each drag's poses and forces over its window) and quality (R^2, median relative error) go into
   `rft_calibration.json` (`RFTCalibration`).

The bed's surface height `surface_z` (world z, m) is the caller's measurement: on the cell, the depth camera's
median height over the container's interior; `probe_surface` measures it by touch instead (the flat scoop lowered
until the F/T feels the top of the bed), which needs no camera. The container's pose and inner size come from
perception and the object database (`BedSite`). Nothing here imports the twin.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import ACTION_DIM, STATE_NAMES
from ..errors import OneShotError
from ..geometry import quat_to_matrix, slerp, yaw_pitch_quat
from ..outputs import atomic_output
from .model import LAWS, LI2013, ZHANG2014, LiLaw, RFTModel, make_law, scoop_model, scoop_plates

CALIBRATION_FORMAT = "oneshot-lerobot rft calibration v1"
DEFAULT_CALIBRATION = Path(__file__).resolve().parent / "default_calibration.json"

CONTROL_PERIOD = 1.0 / 30.0  # s, one env step (constants.CONTROL_RATE)
TCP = slice(STATE_NAMES.index("tcp.x"), STATE_NAMES.index("tcp.z") + 1)
TCP_QUAT = slice(STATE_NAMES.index("tcp.qw"), STATE_NAMES.index("tcp.qz") + 1)
FT_FORCE = slice(STATE_NAMES.index("wrench.fx"), STATE_NAMES.index("wrench.fz") + 1)

MOVE_SPEED = 0.25  # m/s, moves through air
HOVER_HEIGHT = 0.03  # m over the surface: where the tool is tared, before it goes in
TARE_TIME = 0.3  # s held still before the tare (the last TARE_SAMPLES steps are averaged)
TARE_SAMPLES = 5
PLUNGE_TIME = 0.6  # s to lower the tool to its depth
PLUNGE_HOLD = 0.2  # s at depth before the drag
DRAG_SPEED = 0.04  # m/s: slow enough to be quasi-static, fast enough to keep the runs short
DRAG_WINDOW = (0.25, 0.9)  # the share of the drag averaged: after the start-up, before the far wall
WALL_MARGIN = 0.008  # m kept between the tool and the container's inner walls
PROBE_SPEED = 0.02  # m/s, the touch probe's descent
PROBE_FORCE = 0.5  # N upward on the tool: the probe has touched the bed
DEPTH_LOOP_GAIN = 0.3  # per step: the share of the height error added to the target's correction
DEPTH_LOOP_LIMIT = 0.02  # m, the correction stays within this
MIN_MEASURED = 0.2  # N: relative errors are taken against max(|measured|, this)
SURFACE_OFFSET_BOUND = 0.01  # m: the fitted surface offset stays within +- this (about a ball diameter)

# the default drag plan: attack angles (rad, nose down) x depths (m, of the lowest corner)
DEFAULT_PITCHES = (-0.1, 0.1, 0.3, 0.5, 0.7)
DEFAULT_DEPTHS = (0.006, 0.012)


class CalibrationError(OneShotError, ValueError):
    """A calibration that cannot be run or a calibration file that cannot be read (one line)."""


# ------------------------------------------------------------------------------------------------ the cell
@dataclass(frozen=True)
class BedSite:
    """Where the bed is: the source container's inner-floor centre (world, m; its x axis along the world's x, as
    the cell is laid out), its inner length and width (m, the object database), and the surface height (world z)."""

    floor_centre: tuple[float, float, float]
    inner_length: float
    inner_width: float
    surface_z: float | None = None

    def with_surface(self, surface_z: float) -> BedSite:
        return BedSite(self.floor_centre, self.inner_length, self.inner_width, float(surface_z))


def _action(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """A TCP pose target with no wrench target (the env's 13-vector)."""
    a = np.zeros(ACTION_DIM, dtype=np.float32)
    a[0:3] = pos
    a[3:7] = np.asarray(quat) / np.linalg.norm(quat)
    return a


class _Robot:
    """Moves and readings through the env: linear moves of the TCP target, the F/T in the world frame."""

    def __init__(self, env, obs) -> None:
        self.env = env
        self.obs = obs
        self.target = (self.pos.copy(), self.quat.copy())
        self.z_correction = 0.0

    @property
    def state(self) -> np.ndarray:
        return np.asarray(self.obs["agent_pos"], dtype=float)

    @property
    def pos(self) -> np.ndarray:
        return self.state[TCP]

    @property
    def quat(self) -> np.ndarray:
        q = self.state[TCP_QUAT]
        return q / np.linalg.norm(q)

    def force_world(self) -> np.ndarray:
        """What the F/T reads (the support the wrist gives), turned into the world frame."""
        return quat_to_matrix(self.quat) @ self.state[FT_FORCE]

    def move(self, pos, quat, duration: float, record: bool = False) -> list[np.ndarray]:
        """Target moves linearly (and by slerp) from the last target to (pos, quat) over `duration` s."""
        p0, q0 = self.target
        pos, quat = np.asarray(pos, float), np.asarray(quat, float)
        steps = max(int(round(duration / CONTROL_PERIOD)), 1)
        states = []
        for i in range(1, steps + 1):
            s = i / steps
            self.obs, *_ = self.env.step(_action(p0 + s * (pos - p0), slerp(q0, quat, s)))
            if record:
                states.append(self.state.copy())
        self.target = (pos, quat)
        return states

    def hold_depth_move(self, pos, quat, duration: float, z_wanted: float, record: bool = False) -> list[np.ndarray]:
        """A linear move (as `move`) at the height `z_wanted`, the target's height corrected every step by an
        integral loop on the measured TCP height: the bed lifts a compliant arm, the loop keeps the depth planned."""
        p0, q0 = self.target
        pos, quat = np.asarray(pos, float), np.asarray(quat, float)
        steps = max(int(round(duration / CONTROL_PERIOD)), 1)
        states = []
        for i in range(1, steps + 1):
            s = i / steps
            self.z_correction = float(np.clip(self.z_correction + DEPTH_LOOP_GAIN * (z_wanted - self.pos[2]),
                                              -DEPTH_LOOP_LIMIT, DEPTH_LOOP_LIMIT))
            target = p0 + s * (pos - p0)
            target[2] = z_wanted + self.z_correction
            self.obs, *_ = self.env.step(_action(target, slerp(q0, quat, s)))
            if record:
                states.append(self.state.copy())
        self.target = (np.array([pos[0], pos[1], z_wanted]), quat)
        return states

    def travel(self, pos, quat) -> None:
        """A move through air at MOVE_SPEED (at least 0.3 s)."""
        dist = float(np.linalg.norm(np.asarray(pos) - self.target[0]))
        self.move(pos, quat, max(dist / MOVE_SPEED, 0.3))

    def tare(self) -> np.ndarray:
        states = self.move(*self.target, TARE_TIME, record=True)
        forces = [quat_to_matrix(s[TCP_QUAT] / np.linalg.norm(s[TCP_QUAT])) @ s[FT_FORCE] for s in states]
        return np.mean(forces[-TARE_SAMPLES:], axis=0)


def _external_forces(states: Sequence[np.ndarray], tare: np.ndarray) -> np.ndarray:
    """The bed's force on the tool (world, N) at each recorded state: the tared weight minus the support read."""
    out = []
    for s in states:
        q = s[TCP_QUAT] / np.linalg.norm(s[TCP_QUAT])
        out.append(tare - quat_to_matrix(q) @ s[FT_FORCE])
    return np.asarray(out)


def probe_surface(env, site: BedSite, model: RFTModel, *, seed: int | None = None) -> float:
    """The bed's surface height (world z, m) by touch: the scoop, level, lowered over the container's centre at
    PROBE_SPEED until the bed pushes it up by PROBE_FORCE; the surface is then at the floor's underside. It finds the
    top of the grains under the floor (what a depth camera sees too). Resets the env first."""
    obs, _ = env.reset(seed=seed)
    robot = _Robot(env, obs)
    level = yaw_pitch_quat(0.0, 0.0)
    under = model.lowest_point(level)
    cx, cy, cz = site.floor_centre
    robot.travel(np.array([cx, cy, cz + 0.08 + under]), level)
    tare = robot.tare()
    z = cz + 0.08 + under
    step = PROBE_SPEED * CONTROL_PERIOD
    while z > cz + under:
        z -= step
        robot.move(np.array([cx, cy, z]), level, CONTROL_PERIOD)
        up = float(_external_forces([robot.state], tare)[0][2])
        if up >= PROBE_FORCE:
            return float(robot.pos[2] - under)
    raise CalibrationError("probe_surface: the scoop reached the container floor without feeling the bed: "
                           "is the source container where the BedSite says, and is there a bed in it?")


# ------------------------------------------------------------------------------------------------ drags
@dataclass
class DragRun:
    """One drag: its plan (pitch rad, depth m, surface_z m, direction), what the robot recorded over the window
    (TCP positions (T, 3), quaternions w x y z (T, 4), the bed's force on the tool (T, 3), world frame) and the
    mean drag force (N, against the motion)."""

    pitch: float
    depth: float
    surface_z: float
    direction: tuple[float, float, float]
    positions: np.ndarray
    quats: np.ndarray
    forces: np.ndarray
    seed: int | None = None

    @property
    def mean_drag(self) -> float:
        return float(np.mean(-self.forces @ np.asarray(self.direction)))

    def to_json(self) -> dict[str, Any]:
        return {"pitch_rad": self.pitch, "depth_m": self.depth, "surface_z_m": self.surface_z,
                "direction": list(self.direction), "seed": self.seed, "mean_drag_n": round(self.mean_drag, 6),
                "positions_m": np.round(self.positions, 6).tolist(), "quats_wxyz": np.round(self.quats, 7).tolist(),
                "forces_n": np.round(self.forces, 5).tolist()}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> DragRun:
        return cls(float(d["pitch_rad"]), float(d["depth_m"]), float(d["surface_z_m"]),
                   tuple(float(v) for v in d["direction"]), np.asarray(d["positions_m"], float).reshape(-1, 3),
                   np.asarray(d["quats_wxyz"], float).reshape(-1, 4), np.asarray(d["forces_n"], float).reshape(-1, 3),
                   d.get("seed"))


def drag(env, site: BedSite, model: RFTModel, pitch: float, depth: float, *, seed: int | None = None,
         speed: float = DRAG_SPEED) -> DragRun:
    """One straight drag (see the module doc) on a fresh bed; `site.surface_z` must be known."""
    if site.surface_z is None:
        raise CalibrationError("drag: the bed's surface height is unknown (measure it: probe_surface, or depth)")
    obs, _ = env.reset(seed=seed)
    robot = _Robot(env, obs)
    quat = yaw_pitch_quat(0.0, float(pitch))
    R = quat_to_matrix(quat)
    hull = model.plates.hull @ R.T  # the tool's box at this pitch, relative to the TCP
    cx, cy, _ = site.floor_centre
    x_start = cx - site.inner_length / 2 + WALL_MARGIN - hull[:, 0].min()
    x_end = cx + site.inner_length / 2 - WALL_MARGIN - hull[:, 0].max()
    if x_end - x_start < 0.02:
        raise CalibrationError(f"drag: the container ({site.inner_length:.3f} m) leaves no room to drag the tool at "
                               f"pitch {pitch:.2f} rad")
    z_depth = site.surface_z - depth - hull[:, 2].min()
    robot.travel(np.array([x_start, cy, site.surface_z + HOVER_HEIGHT - hull[:, 2].min()]), quat)
    tare = robot.tare()
    robot.move(np.array([x_start, cy, z_depth]), quat, PLUNGE_TIME)
    robot.hold_depth_move(np.array([x_start, cy, z_depth]), quat, PLUNGE_HOLD, z_depth)
    states = robot.hold_depth_move(np.array([x_end, cy, z_depth]), quat, (x_end - x_start) / speed, z_depth,
                                   record=True)
    n = len(states)
    window = states[int(DRAG_WINDOW[0] * n): max(int(DRAG_WINDOW[1] * n), int(DRAG_WINDOW[0] * n) + 1)]
    arr = np.asarray(window)
    quats = arr[:, TCP_QUAT] / np.linalg.norm(arr[:, TCP_QUAT], axis=1, keepdims=True)
    return DragRun(float(pitch), float(depth), float(site.surface_z), (1.0, 0.0, 0.0), arr[:, TCP].copy(), quats,
                   _external_forces(window, tare), seed)


def run_drags(env, site: BedSite, model: RFTModel, plan: Sequence[tuple[float, float]], *, seed: int = 0,
              progress=None) -> list[DragRun]:
    """Drags at each (pitch, depth) of `plan`, each on a fresh bed (env seeds seed, seed + 1, ...)."""
    runs = []
    for i, (pitch, depth) in enumerate(plan):
        runs.append(drag(env, site, model, pitch, depth, seed=seed + i))
        if progress is not None:
            progress(runs[-1])
    return runs


# ------------------------------------------------------------------------------------------------ the fit
def predicted_drag(model: RFTModel, run: DragRun, surface_offset: float = 0.0) -> float:
    """The model's mean drag force (N, against the motion) over a drag's recorded poses, the tool moving along the
    drag's direction (the model is quasi-static: only the direction counts)."""
    d = np.asarray(run.direction, float)
    v = np.broadcast_to(d, run.positions.shape)
    f, _ = model.wrench(run.positions, run.quats, v, run.surface_z + surface_offset)
    return float(np.mean(-f @ d))


# per law: parameter names, initial values, bounds (all but the scale shape the angle dependence)
FIT_PARAMETERS: dict[str, tuple[tuple[str, float, float, float], ...]] = {
    LI2013: (("zeta", 0.3, 1e-4, 100.0),),
    ZHANG2014: (("k", 1.0, 1e-4, 100.0), ("C", 1.0, 0.0, 20.0), ("tan_gamma0", 0.3, 0.02, 5.0)),
}


def _law_from(name: str, values: np.ndarray, fixed: dict[str, float]) -> Any:
    names = [p[0] for p in FIT_PARAMETERS[name]]
    return make_law(name, {**fixed, **dict(zip(names, (float(v) for v in values)))})


def fit_law(plates, runs: Sequence[DragRun], law: str, *, fixed: dict[str, float] | None = None,
            fit_offset: bool = True) -> dict[str, Any]:
    """Least-squares fit of one law's constants (and the surface offset) to the drags' mean forces; residuals are
    relative (against max(|measured|, MIN_MEASURED)), so small and large drags weigh alike.

    Returns {"law", "params", "surface_offset_m", "quality"}."""
    from scipy.optimize import least_squares

    if law not in FIT_PARAMETERS:
        raise CalibrationError(f"fit_law: unknown law {law!r} (choose one of {', '.join(LAWS)})")
    if not runs:
        raise CalibrationError("fit_law: no drags to fit")
    fixed = dict(fixed or {})
    spec = FIT_PARAMETERS[law]
    measured = np.array([r.mean_drag for r in runs])
    scale = np.maximum(np.abs(measured), MIN_MEASURED)
    x0 = [p[1] for p in spec] + ([0.0] if fit_offset else [])
    lo = [p[2] for p in spec] + ([-SURFACE_OFFSET_BOUND] if fit_offset else [])
    hi = [p[3] for p in spec] + ([SURFACE_OFFSET_BOUND] if fit_offset else [])

    def predictions(x: np.ndarray) -> np.ndarray:
        offset = float(x[len(spec)]) if fit_offset else 0.0
        model = RFTModel(plates, _law_from(law, x[: len(spec)], fixed))
        return np.array([predicted_drag(model, r, offset) for r in runs])

    # the scale enters linearly: start it at the best value for the initial shape, then fit everything
    x0 = np.asarray(x0, float)
    p0 = predictions(x0)
    if np.any(p0 > 0):
        x0[0] = float(np.clip(x0[0] * np.sum(p0 * measured / scale**2) / np.sum(p0**2 / scale**2), lo[0], hi[0]))
    result = least_squares(lambda x: (predictions(x) - measured) / scale, x0, bounds=(lo, hi), diff_step=1e-3,
                           x_scale="jac")
    pred = predictions(result.x)
    names = [p[0] for p in spec]
    params = {**fixed, **dict(zip(names, (float(v) for v in result.x[: len(spec)])))}
    return {"law": law, "params": params,
            "surface_offset_m": float(result.x[len(spec)]) if fit_offset else 0.0,
            "quality": quality(measured, pred)}


def quality(measured: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    """R^2 of the predictions and their median relative error (against max(|measured|, MIN_MEASURED))."""
    measured, predicted = np.asarray(measured, float), np.asarray(predicted, float)
    ss_res = float(np.sum((measured - predicted) ** 2))
    ss_tot = float(np.sum((measured - measured.mean()) ** 2))
    rel = np.abs(predicted - measured) / np.maximum(np.abs(measured), MIN_MEASURED)
    return {"r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
            "median_relative_error": float(np.median(rel)), "n_drags": int(len(measured))}


# ------------------------------------------------------------------------------------------------ the artefact
@dataclass
class RFTCalibration:
    """`rft_calibration.json`: the tool, each law's fitted constants, surface offset and quality, the preferred law
    (the better median relative error), how the drags were run, and the drags themselves (`runs`)."""

    tool_dimensions: dict[str, float]
    laws: dict[str, dict[str, Any]]
    preferred: str
    runs: list[DragRun] = field(default_factory=list)
    procedure: dict[str, Any] = field(default_factory=dict)
    format: str = CALIBRATION_FORMAT

    def law(self, name: str | None = None):
        """The fitted stress law (the preferred one by default)."""
        name = name or self.preferred
        if name not in self.laws:
            raise CalibrationError(f"the RFT calibration has no fit of law {name!r} (it has: {', '.join(self.laws)})")
        return make_law(name, self.laws[name]["params"])

    def surface_offset(self, name: str | None = None) -> float:
        return float(self.laws[name or self.preferred].get("surface_offset_m", 0.0))

    def model(self, name: str | None = None) -> RFTModel:
        """The calibrated scoop model; give it `surface_z + surface_offset(name)` as the surface."""
        return scoop_model(self.tool_dimensions, self.law(name))

    def to_json(self) -> dict[str, Any]:
        return {"format": self.format, "preferred": self.preferred, "tool_dimensions": dict(self.tool_dimensions),
                "laws": self.laws, "procedure": self.procedure, "runs": [r.to_json() for r in self.runs]}

    @classmethod
    def from_json(cls, d: Any, *, source: str = "RFT calibration") -> RFTCalibration:
        if not isinstance(d, dict) or d.get("format") != CALIBRATION_FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise CalibrationError(f"{source}: not an RFT calibration (format {got!r}, expected {CALIBRATION_FORMAT!r})")
        try:
            laws = {str(k): dict(v) for k, v in d["laws"].items()}
            unknown = sorted(set(laws) - set(LAWS))
            if unknown:
                raise CalibrationError(f"{source}: unknown law {unknown[0]!r} (known: {', '.join(LAWS)})")
            preferred = str(d["preferred"])
            if preferred not in laws:
                raise CalibrationError(f"{source}: preferred law {preferred!r} has no fit")
            return cls(tool_dimensions={k: float(v) for k, v in d["tool_dimensions"].items()}, laws=laws,
                       preferred=preferred, runs=[DragRun.from_json(r) for r in d.get("runs") or []],
                       procedure=dict(d.get("procedure") or {}))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, CalibrationError):
                raise
            raise CalibrationError(f"{source}: malformed RFT calibration ({type(exc).__name__}: {exc})") from None

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        path = Path(path)
        with atomic_output(path, overwrite=overwrite, what="RFT calibration") as staged:
            staged.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> RFTCalibration:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise CalibrationError(f"{path}: no such RFT calibration file") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise CalibrationError(f"{path}: cannot read the RFT calibration ({exc})") from None
        return cls.from_json(data, source=str(path))


def default_calibration() -> RFTCalibration:
    """The shipped calibration, fitted on the twin (`benchmarks/rft_fit.py --write-default`)."""
    return RFTCalibration.load(DEFAULT_CALIBRATION)


def fit_calibration(tool_dimensions: dict[str, float], runs: Sequence[DragRun], *,
                    laws: Sequence[str] = LAWS, procedure: dict[str, Any] | None = None) -> RFTCalibration:
    """Fit every law in `laws` to `runs`; the preferred law is the one with the lower median relative error."""
    plates = scoop_plates(tool_dimensions)
    fits = {name: fit_law(plates, runs, name) for name in laws}
    preferred = min(fits, key=lambda n: fits[n]["quality"]["median_relative_error"])
    return RFTCalibration(dict(tool_dimensions), fits, preferred, list(runs), dict(procedure or {}))


def calibrate(env, site: BedSite, tool_dimensions: dict[str, float], *,
              pitches: Sequence[float] = DEFAULT_PITCHES, depths: Sequence[float] = DEFAULT_DEPTHS,
              seed: int = 0, laws: Sequence[str] = LAWS, progress=None) -> RFTCalibration:
    """The whole calibration: the surface (by touch unless `site.surface_z` is given), a drag at every
    (pitch, depth), and the fit of each law. `env` is the cell's gymnasium env (obs_type with `agent_pos`)."""
    model = RFTModel(scoop_plates(tool_dimensions), LiLaw())
    surface_from = "caller" if site.surface_z is not None else "touch probe"
    if site.surface_z is None:
        site = site.with_surface(probe_surface(env, site, model, seed=seed))
    plan = [(float(p), float(d)) for p in pitches for d in depths]
    runs = run_drags(env, site, model, plan, seed=seed + 1, progress=progress)
    procedure = {"drag_speed_m_s": DRAG_SPEED, "drag_window": list(DRAG_WINDOW), "surface_z_m": site.surface_z,
                 "surface_from": surface_from,
                 "bed_site": asdict(site), "seed": seed}
    return fit_calibration(tool_dimensions, runs, laws=laws, procedure=procedure)


