"""`oneshot replay` of a demonstration dataset: can the robot follow the person?

A demonstration has no `action`: what the robot would send is the tool trajectory the camera tracked, open loop,
the `--mode replay` baseline (`skills.runtime.replay_actions`, the same rows the baseline sends). The tool is
tracked from the dataset's RGB-D exactly as `oneshot learn` tracks it, the skills are segmented the same way (to
name where the arm fell behind), and the twin is built with the containers where the camera saw them and as many
balls as the dataset's ground truth says the source held (a real rig's dataset has no such column: then the
twin's default count). Per frame the report gives the commanded vs achieved TCP pose (where the arm could not
follow), the achieved pose vs the person's true tool pose where the dataset has it, how close each joint came to
its limit, and the masses the person moved vs what the replay moved.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from .replay import (
    PLOT_FILE,
    REPLAY_FORMAT,
    REPORT_FILE,
    VIDEO_FILE,
    ReplayError,
    ReplayResult,
    parse_episodes,
    recorded_rgb,
)
from .replay import quaternion_angle as _angle

# where the arm "could not follow": a centimetre or five degrees off the commanded tool pose (the twin's impedance
# controller tracks a reachable, slow pose within a few millimetres)
FOLLOW_BOUNDS = {"tcp_pos_m": 0.01, "tcp_angle_rad": math.radians(5.0)}
JOINT_LIMIT_MARGIN = 0.02  # rad: a joint this close to a limit counts as at it
SETTLE_STEPS = 60  # 2 s at 30 Hz after the last frame: the poured balls come to rest before the masses are read
BED_SEED = 0  # the demonstration's bed is not in the dataset: a fixed seed, said in the report
MASS_NAMES = ("source", "target", "scoop", "spilled", "in_flight")
GRAMS_PER_KG = 1000.0


def replay_demo(root: Path, out: Path, *, episodes: str | None = "0", video: bool = False, overwrite: bool = False,
                progress: bool = True) -> ReplayResult:
    """Replay the demonstration episodes of `root` into `out` (report, plot, optional video)."""
    from .. import __version__
    from .._util import json_default
    from ..dataset_io.reading import open_metadata
    from ..outputs import atomic_output, refuse_existing

    t0 = time.perf_counter()
    refuse_existing(out, overwrite=overwrite, what="output")
    total = int(open_metadata(root).total_episodes)
    indices = parse_episodes(episodes, total, root)
    from tqdm import tqdm

    reports, curves = [], []
    with atomic_output(out, overwrite=overwrite, what="output") as staging:
        staging.mkdir()
        videos = []
        for k in tqdm(indices, desc="replay demo", unit="ep", disable=not progress):
            path = staging / VIDEO_FILE.format(index=k) if video else None
            rep, curve = replay_demo_episode(root, k, video_path=path)
            reports.append(rep)
            curves.append(curve)
            if path is not None and path.is_file():
                videos.append(str(out.resolve() / path.name))
        report = {"format": REPLAY_FORMAT, "tool": f"oneshot-lerobot {__version__}", "dataset": str(root.resolve()),
                  "kind": "demo", "episodes": reports, "videos": videos, "all_exact": False,
                  "wall_s": round(time.perf_counter() - t0, 2)}
        (staging / REPORT_FILE).write_text(json.dumps(report, indent=1, default=json_default))
        _plot(staging / PLOT_FILE, curves)
    return DemoReplayResult(out, report)


class DemoReplayResult(ReplayResult):
    def lines(self) -> list[str]:
        rep = self.report
        lines = [f"replayed {len(rep['episodes'])} demonstration episode(s) of {rep['dataset']} on the twin: the arm "
                 f"sent the tracked tool trajectory open loop ({rep['wall_s']:.1f} s)"]
        for ep in rep["episodes"]:
            f = ep["following"]
            lines.append(f"  episode {ep['episode_index']}: {ep['frames']} frames; commanded vs achieved TCP: median "
                         f"{1000 * f['median_pos_m']:.1f} mm, max {1000 * f['max_pos_m']:.1f} mm, max "
                         f"{math.degrees(f['max_angle_rad']):.1f} deg; off by more than "
                         f"{1000 * FOLLOW_BOUNDS['tcp_pos_m']:.0f} mm / {math.degrees(FOLLOW_BOUNDS['tcp_angle_rad']):.0f} "
                         f"deg on {f['frames_off']} frames")
            if f["first_off_frame"] is not None:
                lines.append(f"    first from frame {f['first_off_frame']} ({f['first_off_time_s']} s, skill "
                             f"{f['skill_at_first_off'] or '-'}); worst in {f['worst_skill'] or '-'}")
            if ep.get("vs_person"):
                lines.append(f"    achieved vs the person's true tool pose: median "
                             f"{1000 * ep['vs_person']['median_pos_m']:.1f} mm")
            if ep["joint_limits"]["frames_at_limit"]:
                lines.append(f"    joints at a limit on {ep['joint_limits']['frames_at_limit']} frames "
                             f"({', '.join(ep['joint_limits']['joints'])})")
            for name, v in ep["masses_g"].items():
                person = "unknown" if v["person"] is None else f"{v['person']:.1f} g"
                lines.append(f"    {name}: the person {person}, the replay {v['replay']:.1f} g")
        lines.append(f"report: {self.out / REPORT_FILE}; plot: {self.out / PLOT_FILE}")
        lines += [f"video (person's view | replay): {v}" for v in rep.get("videos", [])]
        return lines


def replay_demo_episode(root: Path, episode: int, *, video_path: Path | None = None) -> tuple[dict, dict]:
    """Track, segment and replay one demonstration episode; (its report, its per-frame curves)."""

    from ..constants import JOINT_NAMES
    from ..learn import (
        DEFAULT_OBJECTS,
        LearnError,
        _container_geometry,
        _track,
        _tracked_poses,
        ground_truth_poses,
        load_episode,
    )
    from ..perception.errors import PerceptionError
    from ..perception.objects import load_objects
    from ..pik.classifier import SkillClassifier
    from ..pik.infer import infer_skills
    from ..skills.runtime import _bridge, replay_actions
    from ..twin.config import TwinConfig
    from ..twin.env import RENDER_ON_REQUEST, make_env
    from .evaluator import UntrackedContainer, place_containers

    try:
        ep = load_episode(root, episode)
        db = load_objects(DEFAULT_OBJECTS)
        geometry = _container_geometry(db)
        tool, containers = _tracked_poses(_track(ep, db), db, geometry)
    except (LearnError, PerceptionError) as exc:
        raise ReplayError(str(exc)) from None
    labels = infer_skills(tool, containers, geometry, ep.fps, SkillClassifier.train()).frame_labels()
    actions = replay_actions(tool)
    person_masses = _truth_masses(ep)
    try:
        cfg = place_containers(TwinConfig(), containers)
    except UntrackedContainer as exc:
        raise ReplayError(f"{root}: episode {episode}: the {exc.role} container is never tracked: the twin cannot "
                          "place it") from None
    n_balls = cfg.n_balls
    if person_masses is not None:
        n_balls = max(1, int(round(sum(person_masses[0].values()) / GRAMS_PER_KG / cfg.ball_mass)))
    cfg = cfg.replace(n_balls=n_balls)
    env = make_env(cfg, container_shift=0.0, max_episode_steps=len(actions) + SETTLE_STEPS + 1,
                   render_policy=RENDER_ON_REQUEST)
    twin = env.unwrapped
    achieved = np.zeros((len(actions), 7))
    joints = np.zeros((len(actions), len(JOINT_NAMES)))
    video = None
    try:
        obs, info = env.reset(seed=BED_SEED)
        if video_path is not None:
            from .video import EpisodeVideo

            video = EpisodeVideo(video_path, fps=ep.fps)
            person = recorded_rgb(root, episode)
        for t, action in enumerate(actions):
            obs, _, _, _, info = env.step(action)
            achieved[t] = obs["agent_pos"][7:14]
            joints[t] = obs["agent_pos"][0:7]
            if video is not None:
                right = twin.sim.render_rgb()
                left = next(person, None)
                if left is not None:
                    h = min(left.shape[0], right.shape[0])
                    right = np.concatenate([left[:h], right[:h]], axis=1)
                video.add(right)
        for _ in range(SETTLE_STEPS):
            obs, _, terminated, truncated, info = env.step(actions[-1])
            if terminated or truncated:
                break
        replay_masses = {k: GRAMS_PER_KG * float(v) for k, v in info["ground_truth"]["mass"].items()}
        lower, upper = twin.arm.lower.copy(), twin.arm.upper.copy()
    finally:
        if video is not None:
            video.close()
        env.close()

    commanded = actions[:, :7].astype(np.float64)
    pos_err = np.linalg.norm(achieved[:, :3] - commanded[:, :3], axis=1)
    ang_err = _angle(achieved[:, 3:7], commanded[:, 3:7])
    off = (pos_err > FOLLOW_BOUNDS["tcp_pos_m"]) | (ang_err > FOLLOW_BOUNDS["tcp_angle_rad"])
    first = int(np.flatnonzero(off)[0]) if off.any() else None
    worst = int(np.argmax(pos_err))
    at_limit = (joints - lower < JOINT_LIMIT_MARGIN) | (upper - joints < JOINT_LIMIT_MARGIN)
    report: dict[str, Any] = {
        "episode_index": episode, "kind": "demo", "frames": len(actions), "fps": ep.fps,
        "twin": {"n_balls": n_balls, "n_balls_from": "ground truth" if person_masses is not None else "default",
                 "bed_seed": BED_SEED, "source_xy_m": list(cfg.source.position),
                 "target_xy_m": list(cfg.target.position)},
        "following": {"median_pos_m": float(np.median(pos_err)), "max_pos_m": float(pos_err.max()),
                      "median_angle_rad": float(np.median(ang_err)), "max_angle_rad": float(ang_err.max()),
                      "bounds": FOLLOW_BOUNDS, "frames_off": int(off.sum()), "first_off_frame": first,
                      "first_off_time_s": None if first is None else round(first / ep.fps, 3),
                      "skill_at_first_off": (labels[first] or None) if first is not None else None,
                      "worst_frame": worst, "worst_skill": labels[worst] or None,
                      "per_skill_median_pos_m": _per_skill(pos_err, labels)},
        "joint_limits": {"margin_rad": JOINT_LIMIT_MARGIN, "frames_at_limit": int(at_limit.any(axis=1).sum()),
                         "joints": [JOINT_NAMES[j] for j in np.flatnonzero(at_limit.any(axis=0))]},
        "masses_g": {},
        "tracker_lost_frames": int((~np.all(np.isfinite(tool), axis=1)).sum()),
    }
    try:
        truth_tool = ground_truth_poses(ep)["tool"]
        from ..geometry import pose_from_xyzw

        tpos, tquat = pose_from_xyzw(_bridge(truth_tool))
        report["vs_person"] = {"median_pos_m": float(np.median(np.linalg.norm(achieved[:, :3] - tpos, axis=1))),
                               "median_angle_rad": float(np.median(_angle(achieved[:, 3:7], tquat)))}
    except LearnError:
        report["vs_person"] = None
    if person_masses is not None:
        last = person_masses[-1]
        for name, key in (("transferred_g", "target"), ("spilled_g", "spilled"), ("left_in_scoop_g", "scoop")):
            report["masses_g"][name] = {"person": round(last.get(key, 0.0), 3),
                                        "replay": round(replay_masses.get(key, 0.0), 3)}
    else:
        report["masses_g"] = {"transferred_g": {"person": None, "replay": replay_masses.get("target", 0.0)}}
    return report, {"pos": pos_err, "angle": ang_err, "labels": labels, "fps": ep.fps, "episode": episode}


def _truth_masses(ep) -> list[dict[str, float]] | None:
    """Per frame, the dataset's ground-truth masses (g) by region, or None (a real rig's dataset)."""
    from ..learn import GT_MASSES_KEY

    feature = ep.features.get(GT_MASSES_KEY)
    if feature is None or GT_MASSES_KEY not in ep.table.columns:
        return None
    names = list(feature.get("names") or MASS_NAMES)
    rows = [np.asarray(v, dtype=float).reshape(-1) for v in ep.table[GT_MASSES_KEY]]
    return [{n: GRAMS_PER_KG * float(r[i]) for i, n in enumerate(names)} for r in rows]


def _per_skill(err: np.ndarray, labels: list[str]) -> dict[str, float]:
    out: dict[str, list[float]] = {}
    for e, label in zip(err, labels):
        out.setdefault(label or "-", []).append(float(e))
    return {k: float(np.median(v)) for k, v in out.items()}


def _plot(path: Path, curves: list[dict]) -> Path:
    """Commanded vs achieved TCP error along each demonstration, the follow bounds dashed, skills as bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for c in curves:
        t = np.arange(len(c["pos"])) / c["fps"]
        axes[0].plot(t, 1000 * c["pos"], lw=1, label=f"episode {c['episode']}")
        axes[1].plot(t, np.degrees(c["angle"]), lw=1)
    axes[0].axhline(1000 * FOLLOW_BOUNDS["tcp_pos_m"], color="k", ls="--", lw=0.8)
    axes[1].axhline(math.degrees(FOLLOW_BOUNDS["tcp_angle_rad"]), color="k", ls="--", lw=0.8)
    if curves:
        labels, fps = curves[0]["labels"], curves[0]["fps"]
        colours = {name: f"C{i % 10}" for i, name in enumerate(sorted(set(labels)))}
        start = 0
        for k in range(1, len(labels) + 1):
            if k == len(labels) or labels[k] != labels[start]:
                if labels[start]:
                    for ax in axes:
                        ax.axvspan(start / fps, k / fps, alpha=0.07, color=colours[labels[start]], lw=0)
                    axes[0].text(start / fps, 1.01, labels[start], transform=axes[0].get_xaxis_transform(), fontsize=7)
                start = k
    axes[0].set_ylabel("TCP position error (mm)")
    axes[1].set_ylabel("TCP angle error (deg)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7)
    fig.suptitle("the arm replaying the tracked tool trajectory: commanded vs achieved (dashed: could not follow)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
