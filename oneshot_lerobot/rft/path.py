"""The least-resistance scoop path (paper section III-C): the pitch along the demonstrated path that costs the
least RFT work while the scoop still fills.

The paper's variational problem, min over g(x) of w(g(x)) = integral of F(x, x') dx subject to the boundary
conditions h(x) (the demonstrated entry and exit poses), solved here over the tool's pitch at K waypoints:

- the path's positions stay the demonstration's; at K waypoints spread evenly from the first to the last pose the
  tool pitches about its own y axis by an offset (rad, nose down positive), linear in between: exactly what the
  scoop skill's `orientation_offsets` tunable does (`skills.library.pitch_along`, `skills.spec`: K = 5, bounds
  +-0.35 rad), so the result plugs into the `SkillSpec` as it is;
- the objective is the RFT work along the pitched path (`RFTModel.work_along`), relative to the demonstration's;
- the boundary conditions are equality constraints: offset 0 at the first and the last waypoint (the demonstrated
  entry and exit poses are kept);
- the filling constraint: the predicted retained volume (`RFTModel.retained_volume`: the bed volume swept into the
  bowl through its open front, at most what the bowl holds in the exit orientation) is at least `fill_ratio` times
  the demonstration's;
- scipy's SLSQP (equality and inequality constraints, bounds) from a few starts, the best feasible result kept.

`plot_pitch_profiles` draws the pitch along the path for the demonstration, the RFT path and (when given) a
learned one, with the predicted work of each in the legend.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import pose_from_xyzw, quat_to_matrix
from ..skills.library import pitch_along
from ..skills.spec import SCOOP_OFFSET_LIMIT, SCOOP_WAYPOINTS
from .model import RFTModel, Surface

FILL_RATIO = 1.0  # the RFT path sweeps at least this share of the demonstration's volume into the bowl
SLSQP_STEP = 1e-3  # rad: finite-difference step of the gradients (the plates make the work piecewise smooth)
SLSQP_MAX_ITER = 100
SLSQP_TOLERANCE = 1e-6
MAX_SAMPLES = 24  # the optimiser works on at most this many poses of the path, evenly subsampled (ends kept)
START_OFFSETS = (0.0, -0.15, 0.15)  # rad, interior starting offsets tried (the best feasible result is kept)
FEASIBILITY_TOLERANCE = 1e-4  # relative: a fill ratio this far below its bound still counts as met


def pitch_of(quats: np.ndarray) -> np.ndarray:
    """Nose-down pitch (rad) of each orientation (w x y z): the tool x axis's angle below the horizontal."""
    out = []
    for q in np.atleast_2d(np.asarray(quats, float)):
        x = quat_to_matrix(q / np.linalg.norm(q))[:, 0]
        out.append(math.atan2(-x[2], math.hypot(x[0], x[1])))
    return np.asarray(out)


def path_from_relative_trajectory(trajectory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A skill's relative trajectory X_i (rows x y z qx qy qz qw, the container's frame) as positions (n, 3) and
    quaternions w x y z (n, 4); the surface height is then over the container's inner floor."""
    return pose_from_xyzw(np.asarray(trajectory, float))


def apply_offsets(quats: np.ndarray, offsets: Sequence[float]) -> np.ndarray:
    """The orientations pitched by K waypoint offsets, as the scoop skill applies its `orientation_offsets`."""
    offsets = np.asarray(offsets, float)
    if not np.any(offsets):
        return np.asarray(quats, float)
    return pitch_along(np.asarray(quats, float), offsets)


@dataclass(frozen=True)
class LeastResistancePath:
    """The solution: K pitch offsets relative to the demonstration, the predicted work and retained volume of both
    paths, and the optimiser's verdict."""

    offsets: tuple[float, ...]
    work_demo_j: float
    work_rft_j: float
    retained_demo_m3: float
    retained_rft_m3: float
    fill_ratio: float
    success: bool
    message: str
    iterations: int

    @property
    def work_saving(self) -> float:
        """Predicted share of the demonstration's work the RFT path saves (0.2 = 20% less)."""
        return 1.0 - self.work_rft_j / self.work_demo_j if self.work_demo_j > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        return {"offsets_rad": list(self.offsets), "work_demo_j": self.work_demo_j, "work_rft_j": self.work_rft_j,
                "work_saving": self.work_saving, "retained_demo_m3": self.retained_demo_m3,
                "retained_rft_m3": self.retained_rft_m3, "fill_ratio": self.fill_ratio, "success": self.success,
                "message": self.message, "iterations": self.iterations}


def least_resistance_path(model: RFTModel, positions: np.ndarray, quats: np.ndarray, surface: Surface, *,
                          waypoints: int = SCOOP_WAYPOINTS, bound: float = SCOOP_OFFSET_LIMIT,
                          fill_ratio: float = FILL_RATIO, fix_ends: bool = True) -> LeastResistancePath:
    """Pitch offsets at `waypoints` points minimising the RFT work along the demonstrated path (positions (n, 3),
    quaternions w x y z (n, 4), in the frame of `surface`), keeping the entry and exit poses (`fix_ends`) and at
    least `fill_ratio` of the demonstration's retained volume (the optimiser sees at most MAX_SAMPLES poses). Offsets within +-`bound` rad."""
    from scipy.optimize import minimize

    positions = np.asarray(positions, float)
    quats = np.asarray(quats, float)
    if len(positions) < 2 or len(positions) != len(quats):
        raise ValueError(f"least_resistance_path: need matching positions and quaternions (>= 2), got "
                         f"{len(positions)} and {len(quats)}")
    if waypoints < 1:
        raise ValueError(f"least_resistance_path: waypoints={waypoints} must be at least 1")
    if fix_ends and waypoints < 3:
        raise ValueError("least_resistance_path: with fixed ends it takes at least 3 waypoints to change anything")
    full_positions, full_quats = positions, quats
    keep = np.unique(np.linspace(0, len(positions) - 1, min(len(positions), MAX_SAMPLES)).round().astype(int))
    positions, quats = positions[keep], quats[keep]
    work_demo = model.work_along(positions, quats, surface)
    swept_demo = model.retained_volume(positions, quats, surface)
    work_scale = work_demo if work_demo > 0 else 1.0
    swept_scale = swept_demo if swept_demo > 0 else 1.0

    def work(x: np.ndarray) -> float:
        return model.work_along(positions, apply_offsets(quats, x), surface) / work_scale

    def fill(x: np.ndarray) -> float:
        if swept_demo <= 0:  # the demonstration keeps nothing the model sees: nothing to keep, no constraint
            return 0.0
        return model.retained_volume(positions, apply_offsets(quats, x), surface) / swept_scale - fill_ratio

    constraints = [{"type": "ineq", "fun": fill}] if swept_demo > 0 else []
    if fix_ends:
        constraints.append({"type": "eq", "fun": lambda x: np.array([x[0], x[-1]])})
    bounds = [(-bound, bound)] * waypoints
    best = None
    for start in START_OFFSETS:
        x0 = np.full(waypoints, float(start))
        if fix_ends:
            x0[0] = x0[-1] = 0.0
        res = minimize(work, x0, method="SLSQP", bounds=bounds, constraints=constraints,
                       options={"maxiter": SLSQP_MAX_ITER, "ftol": SLSQP_TOLERANCE, "eps": SLSQP_STEP})
        x = np.clip(res.x, -bound, bound)
        if fix_ends:
            x[0] = x[-1] = 0.0  # exactly, not to SLSQP's tolerance
        feasible = fill(x) >= -FEASIBILITY_TOLERANCE
        value = work(x)
        if feasible and (best is None or value < best[1]):
            best = (x, value, res)
    if best is None or best[1] >= 1.0:  # nothing feasible beats the demonstration: keep it
        x = np.zeros(waypoints)
        message = ("no start met the constraints: the demonstration's pitch is kept" if best is None else
                   "the demonstration's pitch is already the least-resistance one the constraints allow")
        iterations = 0 if best is None else int(best[2].nit)
        ok = best is not None
    else:
        x, _, res = best
        message, iterations, ok = str(res.message), int(res.nit), True
    tuned = apply_offsets(full_quats, x)  # reported on the whole path
    return LeastResistancePath(
        offsets=tuple(float(v) for v in x), work_demo_j=model.work_along(full_positions, full_quats, surface),
        work_rft_j=model.work_along(full_positions, tuned, surface),
        retained_demo_m3=model.retained_volume(full_positions, full_quats, surface),
        retained_rft_m3=model.retained_volume(full_positions, tuned, surface), fill_ratio=fill_ratio, success=ok,
        message=message, iterations=iterations)


def plot_pitch_profiles(positions: np.ndarray, quats: np.ndarray, out: str | Path, *,
                        profiles: Mapping[str, Sequence[float]], model: RFTModel | None = None,
                        surface: Surface | None = None, title: str = "Scoop pitch along the path") -> Path:
    """A PNG of the tool's pitch (deg, nose down positive) along the path (its share of the path length) for the
    demonstration and each named set of waypoint offsets in `profiles` (e.g. {"RFT path": ..., "learned": ...}),
    each labelled with its predicted RFT work when `model` and `surface` are given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    positions = np.asarray(positions, float)
    quats = np.asarray(quats, float)
    seg = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(seg)])
    along = along / along[-1] if along[-1] > 0 else np.linspace(0.0, 1.0, len(positions))
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=110)
    for name, offsets in {"demonstration": (), **dict(profiles)}.items():
        q = apply_offsets(quats, offsets) if len(offsets) else quats
        label = name
        if model is not None and surface is not None:
            label += f" (RFT work {1000 * model.work_along(positions, q, surface):.1f} mJ)"
        line = ax.plot(along, np.degrees(pitch_of(q)), label=label, lw=2 if name != "demonstration" else 1.5)
        if len(offsets) > 1:
            k = np.linspace(0, len(q) - 1, len(offsets)).round().astype(int)
            ax.plot(along[k], np.degrees(pitch_of(q[k])), "o", color=line[0].get_color(), ms=4)
    ax.set_xlabel("share of the scoop path")
    ax.set_ylabel("pitch (deg, nose down +)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
