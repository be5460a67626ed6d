"""Per-episode task metrics: how much was scooped, transferred and spilled, at what effort, and how skills ended.

Why a tracker and not just the last `info`: the mass scooped is a peak (the scoop empties again when it pours),
and the reward sums over the episode, so both need every step. Everything else is read from the final `info`
(ground truth) and from the policy runtime's report (what the robot itself believes, from its wrist F/T sensor).

Ground truth masses come from `info["ground_truth"]["mass"]` (kg: source, target, scoop, spilled, in_flight);
success is the env's own `info["is_success"]` at the end (SUCCESS_MIN_TRANSFER in the target and at most
SUCCESS_MAX_SPILL spilled). Units are SI inside (kg, J, s); `as_dict` adds grams for people.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

G_PER_KG = 1000.0
MASS_KEYS = ("source", "target", "scoop", "spilled", "in_flight")
TIMEOUT_OUTCOME = "timeout"


@dataclass(frozen=True)
class EpisodePlan:
    """What one episode is, fixed before it runs: index, env seed, ball count, and whether it is filmed."""

    index: int
    seed: int
    n_balls: int
    video: bool = False


@dataclass
class EpisodeMetrics:
    """One finished episode. Masses in kg, effort in J, times in s, positions in m (world frame)."""

    index: int
    seed: int
    n_balls: int
    source_xy: tuple[float, float]
    target_xy: tuple[float, float]
    source_shift_m: tuple[float, float]
    target_shift_m: tuple[float, float]
    steps: int
    duration_s: float
    terminated: bool  # the delivery settled before the step limit
    truncated: bool  # the step limit ended it
    success: bool
    sum_reward: float
    max_reward: float
    initial_source_kg: float
    scooped_kg: float  # ground truth: the peak payload in the scoop
    transferred_kg: float  # ground truth: in the target container at the end
    spilled_kg: float  # ground truth: outside every container, at rest, at the end
    in_flight_kg: float  # ground truth: outside every container, still moving, at the end
    left_in_scoop_kg: float
    effort_j: float | None  # mechanical work of the arm's joints over the episode
    ft_estimate: dict[str, float] | None = None  # the runtime F/T estimate: scooped, carried, delivered, lost (kg)
    skills: list[dict[str, Any]] = field(default_factory=list)  # per skill: name, outcome, times, payload
    skill_timed_out: bool = False
    final_mass: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0  # real time the episode took in its worker (not part of the result's identity)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, with grams beside kilograms where people read them."""
        d = asdict(self)
        for key in ("scooped", "transferred", "spilled", "in_flight", "left_in_scoop", "initial_source"):
            d[f"{key}_g"] = round(d[f"{key}_kg"] * G_PER_KG, 3)
        if self.ft_estimate:
            d["ft_estimate_g"] = {k.replace("_kg", "_g"): round(v * G_PER_KG, 3)
                                  for k, v in self.ft_estimate.items()
                                  if isinstance(v, (int, float)) and not isinstance(v, bool)}
        return d

    def skill_outcomes(self) -> str:
        """`approach:goal scoop:timeout ...`, for one-line summaries."""
        return " ".join(f"{s.get('skill', '?')}:{s.get('outcome', '?')}" for s in self.skills) or "-"


class MetricsTracker:
    """Follows one episode step by step and turns it into `EpisodeMetrics` at the end."""

    def __init__(self, plan: EpisodePlan, nominal_source_xy, nominal_target_xy, env_cfg, reset_info: dict) -> None:
        self.plan = plan
        self.source_xy = tuple(float(v) for v in env_cfg.source.position)
        self.target_xy = tuple(float(v) for v in env_cfg.target.position)
        self.source_shift = tuple(float(a - b) for a, b in zip(self.source_xy, nominal_source_xy))
        self.target_shift = tuple(float(a - b) for a, b in zip(self.target_xy, nominal_target_xy))
        mass = _mass(reset_info)
        self.initial_source = mass.get("source", 0.0)
        self.peak_scoop = mass.get("scoop", 0.0)
        self.rewards: list[float] = []
        self.last_info = reset_info
        self.terminated = False
        self.truncated = False

    def step(self, reward: float, terminated: bool, truncated: bool, info: dict) -> None:
        self.rewards.append(float(reward))
        mass = _mass(info)
        self.peak_scoop = max(self.peak_scoop, mass.get("scoop", 0.0))
        self.last_info = info
        self.terminated, self.truncated = bool(terminated), bool(truncated)

    def finish(self, runtime_report: dict | None, fps: float) -> EpisodeMetrics:
        info = self.last_info
        mass = _mass(info)
        metrics = info.get("metrics") or {}
        steps = len(self.rewards)
        report = runtime_report or {}
        skills = [dict(s) for s in report.get("skills", []) or []]
        ft = report.get("ft_estimate")
        ft = {k: float(v) for k, v in ft.items() if isinstance(v, (int, float))} if isinstance(ft, dict) else None
        final_info = info.get("final_info") or {}
        success = bool(final_info.get("is_success", info.get("is_success", False)))
        return EpisodeMetrics(
            index=self.plan.index, seed=self.plan.seed, n_balls=self.plan.n_balls,
            source_xy=self.source_xy, target_xy=self.target_xy,
            source_shift_m=self.source_shift, target_shift_m=self.target_shift,
            steps=steps, duration_s=float(metrics.get("time_s", steps / fps)),
            terminated=self.terminated, truncated=self.truncated, success=success,
            sum_reward=float(np.sum(self.rewards)) if self.rewards else 0.0,
            max_reward=float(np.max(self.rewards)) if self.rewards else 0.0,
            initial_source_kg=self.initial_source, scooped_kg=self.peak_scoop,
            transferred_kg=mass.get("target", 0.0), spilled_kg=mass.get("spilled", 0.0),
            in_flight_kg=mass.get("in_flight", 0.0), left_in_scoop_kg=mass.get("scoop", 0.0),
            effort_j=float(metrics["effort_j"]) if "effort_j" in metrics else None,
            ft_estimate=ft, skills=skills,
            skill_timed_out=any(s.get("outcome") == TIMEOUT_OUTCOME for s in skills),
            final_mass={k: mass.get(k, 0.0) for k in MASS_KEYS},
        )


def _mass(info: dict) -> dict[str, float]:
    gt = (info or {}).get("ground_truth") or {}
    return {k: float(v) for k, v in (gt.get("mass") or {}).items()}


def median_or_nan(values) -> float:
    vals = [float(v) for v in values if v is not None]
    return float(np.median(vals)) if vals else float("nan")
