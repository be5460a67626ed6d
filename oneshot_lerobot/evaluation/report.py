"""What an evaluation reports: `eval_info.json` in LeRobot's shape, summary lines for the terminal, a metrics plot.

`eval_info.json` carries both shapes `lerobot-eval` 0.4.4 produces, so LeRobot users and their scripts find what
they expect: `per_episode` + `aggregated` (what `eval_policy` returns: episode_ix, sum_reward, max_reward,
success, seed; avg_sum_reward, avg_max_reward, pc_success, eval_s, eval_ep_s) and `per_task` + `per_group` +
`overall` (what the `lerobot-eval` script writes to its eval_info.json), plus `video_paths`. The task's own
figures (grams scooped, transferred and spilled, the F/T estimate, effort, duration, skill outcomes) are extra keys
of each `per_episode` entry and of `aggregated`, and the run's provenance is under `oneshot`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .metrics import G_PER_KG, EpisodeMetrics, median_or_nan

TASK_GROUP = "scooping"
EVAL_INFO_FILE = "eval_info.json"
PLOT_FILE = "metrics.png"
PER_EPISODE_LINES_MAX = 30  # longer runs print only the summary


def _success_thresholds() -> tuple[float, float]:
    from ..constants import SUCCESS_MAX_SPILL_KG, SUCCESS_MIN_TRANSFER_KG

    return SUCCESS_MIN_TRANSFER_KG, SUCCESS_MAX_SPILL_KG


def success_definition() -> str:
    lo, hi = _success_thresholds()
    return (f"at the end of the episode at least {lo * G_PER_KG:g} g in the target container and at most "
            f"{hi * G_PER_KG:g} g spilled outside every container (ground truth)")


def _g(kg: float | None) -> float | None:
    return None if kg is None else round(float(kg) * G_PER_KG, 3)


def _ft_grams(ft: dict) -> dict[str, Any] | None:
    """The F/T estimate in grams; its flags (e.g. `delivered_provisional`) stay flags."""
    if not ft:
        return None
    return {(k if isinstance(v, bool) else k.removesuffix("_kg") + "_g"): (v if isinstance(v, bool) else _g(v))
            for k, v in ft.items()}


def per_episode_entry(m: EpisodeMetrics, video_path: str | None) -> dict[str, Any]:
    """LeRobot's per-episode keys first, then the task's metrics."""
    ft = m.ft_estimate or {}
    return {
        "episode_ix": m.index,
        "sum_reward": m.sum_reward,
        "max_reward": m.max_reward,
        "success": m.success,
        "seed": m.seed,
        "n_balls": m.n_balls,
        "source_xy_m": list(m.source_xy),
        "target_xy_m": list(m.target_xy),
        "container_shift_m": {"source": list(m.source_shift_m), "target": list(m.target_shift_m)},
        "steps": m.steps,
        "duration_s": m.duration_s,
        "terminated": m.terminated,
        "truncated": m.truncated,
        "scooped_g": _g(m.scooped_kg),
        "transferred_g": _g(m.transferred_kg),
        "spilled_g": _g(m.spilled_kg),
        "in_flight_g": _g(m.in_flight_kg),
        "left_in_scoop_g": _g(m.left_in_scoop_kg),
        "initial_source_g": _g(m.initial_source_kg),
        "ft_estimate_g": _ft_grams(ft),
        "effort_j": m.effort_j,
        "skills": m.skills,
        "skill_timed_out": m.skill_timed_out,
        "video_path": video_path,
        "wall_s": round(m.wall_s, 3),
    }


def within_goal(transferred_kg: float, spilled_kg: float, goal_kg: float) -> bool:
    """A coached goal met by one episode: |transferred - goal| within the coaching band (+-5 g) and no more spilled
    than success allows (ground truth). The eval's and the coaching benchmark's one rule."""
    from ..constants import GOAL_TOLERANCE_KG, SUCCESS_MAX_SPILL_KG

    return abs(transferred_kg - goal_kg) <= GOAL_TOLERANCE_KG and spilled_kg <= SUCCESS_MAX_SPILL_KG


def aggregate(metrics: Sequence[EpisodeMetrics], eval_s: float, goal_kg: float | None = None) -> dict[str, Any]:
    """LeRobot's aggregated keys (pc_success in percent), then medians of the task's metrics; for a policy whose pour
    is metered to a goal, how many episodes met it."""
    n = len(metrics)
    ft_delivered = [m.ft_estimate.get("delivered_kg") for m in metrics if m.ft_estimate]
    goal = {}
    if goal_kg is not None:
        hits = sum(within_goal(m.transferred_kg, m.spilled_kg, goal_kg) for m in metrics)
        goal = {"goal_g": goal_kg * G_PER_KG, "n_within_goal": int(hits),
                "pc_within_goal": 100.0 * hits / n if n else float("nan")}
    return {
        "avg_sum_reward": float(np.nanmean([m.sum_reward for m in metrics])) if n else float("nan"),
        "avg_max_reward": float(np.nanmean([m.max_reward for m in metrics])) if n else float("nan"),
        "pc_success": float(np.mean([m.success for m in metrics]) * 100) if n else float("nan"),
        "eval_s": eval_s,
        "eval_ep_s": eval_s / max(1, n),
        "n_episodes": n,
        "n_success": int(sum(m.success for m in metrics)),
        "median_scooped_g": median_or_nan(m.scooped_kg * G_PER_KG for m in metrics),
        "median_transferred_g": median_or_nan(m.transferred_kg * G_PER_KG for m in metrics),
        "median_spilled_g": median_or_nan(m.spilled_kg * G_PER_KG for m in metrics),
        "median_ft_delivered_g": median_or_nan(v * G_PER_KG for v in ft_delivered if v is not None),
        "median_effort_j": median_or_nan(m.effort_j for m in metrics),
        "median_duration_s": median_or_nan(m.duration_s for m in metrics),
        "n_skill_timeouts": int(sum(m.skill_timed_out for m in metrics)),
        **goal,
    }


def eval_info(metrics: Sequence[EpisodeMetrics], video_paths: Sequence[str], eval_s: float,
              provenance: dict[str, Any]) -> dict[str, Any]:
    """The whole `eval_info.json`."""
    metrics = sorted(metrics, key=lambda m: m.index)
    videos = {int(Path(p).stem.rsplit("_", 1)[-1]): p for p in video_paths}
    agg = aggregate(metrics, eval_s, provenance.get("goal_kg"))
    lerobot_agg = {k: agg[k] for k in ("avg_sum_reward", "avg_max_reward", "pc_success", "n_episodes", "eval_s",
                                       "eval_ep_s")}
    return {
        "per_episode": [per_episode_entry(m, videos.get(m.index)) for m in metrics],
        "aggregated": agg,
        "per_task": [{"task_group": TASK_GROUP, "task_id": 0, "metrics": {
            "sum_rewards": [m.sum_reward for m in metrics],
            "max_rewards": [m.max_reward for m in metrics],
            "successes": [m.success for m in metrics],
            "video_paths": list(video_paths),
        }}],
        "per_group": {TASK_GROUP: {**{k: lerobot_agg[k] for k in ("avg_sum_reward", "avg_max_reward", "pc_success",
                                                                   "n_episodes")},
                                   "video_paths": list(video_paths)}},
        "overall": {**lerobot_agg, "video_paths": list(video_paths)},
        "video_paths": list(video_paths),
        "oneshot": {**provenance, "success_definition": success_definition()},
    }


def _fmt(v: float | None, digits: int = 1) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def summary_lines(info: dict[str, Any], out: Path | None = None) -> list[str]:
    """What the terminal shows after an evaluation: the per-episode table (short runs), the figures, the files."""
    agg, prov, eps = info["aggregated"], info["oneshot"], info["per_episode"]
    lines = [f"evaluated {prov.get('policy')} (mode {prov.get('mode')}) on {agg['n_episodes']} twin episodes; "
             f"{prov.get('suite_description', '')}"]
    if len(eps) <= PER_EPISODE_LINES_MAX:
        lines.append("  ep  seed  balls  shift src/tgt (cm)  scooped g  moved g  spilled g  F/T moved g  effort J  "
                     "time s  ok  skills")
        for e in eps:
            sh = e["container_shift_m"]
            shift = (f"{math.hypot(*sh['source']) * 100:4.1f}/{math.hypot(*sh['target']) * 100:4.1f}")
            ft = (e.get("ft_estimate_g") or {}).get("delivered_g")
            skills = " ".join(f"{s.get('skill', '?')}:{s.get('outcome', '?')}" for s in e["skills"]) or "-"
            lines.append(f"  {e['episode_ix']:>2}  {e['seed']:>4}  {e['n_balls']:>5}  {shift:>19}  "
                         f"{_fmt(e['scooped_g']):>9}  {_fmt(e['transferred_g']):>7}  {_fmt(e['spilled_g']):>9}  "
                         f"{_fmt(ft):>11}  {_fmt(e['effort_j'], 2):>8}  {_fmt(e['duration_s']):>6}  "
                         f"{'yes' if e['success'] else 'no ':>3}  {skills}")
    lines.append(f"  success rate {agg['pc_success']:.1f}% ({agg['n_success']}/{agg['n_episodes']}); success = "
                 f"{info['oneshot']['success_definition']}")
    if agg.get("goal_g") is not None:
        from ..constants import GOAL_TOLERANCE_KG

        band_g, spill_g = GOAL_TOLERANCE_KG * G_PER_KG, _success_thresholds()[1] * G_PER_KG
        lines.append(f"  goal {agg['goal_g']:g} g (the policy's metered pour): within +-{band_g:g} g with at most "
                     f"{spill_g:g} g spilled in {agg['pc_within_goal']:.1f}% ({agg['n_within_goal']}/"
                     f"{agg['n_episodes']})")
    lines.append(f"  median per episode: scooped {_fmt(agg['median_scooped_g'])} g, transferred "
                 f"{_fmt(agg['median_transferred_g'])} g, spilled {_fmt(agg['median_spilled_g'])} g, F/T-estimated "
                 f"delivered {_fmt(agg['median_ft_delivered_g'])} g, effort {_fmt(agg['median_effort_j'], 2)} J, "
                 f"duration {_fmt(agg['median_duration_s'])} s")
    lines.append(f"  episodes with a skill timeout: {agg['n_skill_timeouts']}; eval took {agg['eval_s']:.0f} s "
                 f"({agg['eval_ep_s']:.1f} s an episode)")
    if out is not None:
        out = Path(out)
        lines.append(f"  eval_info.json  {out / EVAL_INFO_FILE}")
        lines.append(f"  plot            {out / PLOT_FILE}")
        if info["video_paths"]:
            lines.append(f"  videos          {out / 'videos'} ({len(info['video_paths'])}: "
                         f"{', '.join(Path(p).name for p in info['video_paths'])})")
        roll = prov.get("rollouts")
        if roll:
            lines.append(f"  rollouts        {out / roll['root']} (LeRobotDataset('{roll['repo_id']}', "
                         f"root='{out / roll['root']}'); skill vocabulary and episode metadata in meta/eval.json)")
    return lines


LEGEND_HEADROOM = 1.35  # y range above the tallest bar or threshold, so the legend does not cover bars


def _headroom(ax, series, threshold: float) -> None:
    values = [v for arr in series for v in np.asarray(arr, dtype=float) if np.isfinite(v)]
    ax.set_ylim(0.0, LEGEND_HEADROOM * max([threshold, *values]))


def plot_metrics(path: Path, info: dict[str, Any]) -> Path:
    """Per-episode bars: transferred and spilled g with the success thresholds, effort, duration; failures hatched."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = info["per_episode"]
    lo, hi = _success_thresholds()
    x = np.arange(len(eps))
    ok = np.array([e["success"] for e in eps], dtype=bool)
    hatch = ["" if s else "//" for s in ok]

    def col(key):
        return np.array([np.nan if e.get(key) is None else float(e[key]) for e in eps])

    fig, axes = plt.subplots(4, 1, figsize=(max(6.0, 0.35 * len(eps) + 3), 9.5), sharex=True)
    ax = axes[0]
    ax.bar(x, col("transferred_g"), color="#4C72B0", hatch=hatch, edgecolor="white")
    ax.axhline(lo * G_PER_KG, color="#2CA02C", ls="--", lw=1.2, label=f">= {lo * G_PER_KG:g} g to succeed")
    ft = np.array([np.nan if not e.get("ft_estimate_g") else (e["ft_estimate_g"].get("delivered_g") or np.nan)
                   for e in eps], dtype=float)
    if np.isfinite(ft).any():
        ax.plot(x, ft, "k_", ms=14, mew=2, label="F/T estimate")
    ax.set_ylabel("transferred (g)")
    _headroom(ax, [col("transferred_g"), ft], lo * G_PER_KG)
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    policy = Path(str(info["oneshot"].get("policy")))
    ax.set_title(f"{policy.parent.name}/{policy.name} (mode {info['oneshot'].get('mode')}): success "
                 f"{info['aggregated']['pc_success']:.0f}% of {len(eps)} (hatched = failed)", fontsize=10)
    ax = axes[1]
    ax.bar(x, col("spilled_g"), color="#C44E52", hatch=hatch, edgecolor="white")
    ax.axhline(hi * G_PER_KG, color="#C44E52", ls="--", lw=1.2, label=f"<= {hi * G_PER_KG:g} g to succeed")
    ax.set_ylabel("spilled (g)")
    _headroom(ax, [col("spilled_g")], hi * G_PER_KG)
    ax.legend(loc="upper right", fontsize=8)
    axes[2].bar(x, col("effort_j"), color="#8172B3", hatch=hatch, edgecolor="white")
    axes[2].set_ylabel("effort (J)")
    axes[3].bar(x, col("duration_s"), color="#937860", hatch=hatch, edgecolor="white")
    timed_out = [i for i, e in enumerate(eps) if e.get("skill_timed_out")]
    if timed_out:
        axes[3].plot(timed_out, col("duration_s")[timed_out], "rv", label="a skill timed out")
        axes[3].legend(loc="upper right", fontsize=8)
    axes[3].set_ylabel("duration (s)")
    axes[3].set_xlabel("episode")
    axes[3].set_xticks(x)
    for a in axes:
        a.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
