"""`oneshot replay`: an episode of a dataset the project wrote, re-executed on the twin from the dataset alone.

The design's dataset-first pipeline: an episode in a LeRobot dataset is enough to reproduce what happened.
- A rollout episode (eval `rollouts/`, self-evaluation `selfeval/rollouts`, coaching `coach/rollouts`): the twin is
  rebuilt from the dataset's metadata (`replay_meta`: the nominal twin's config, the container shift, the step limit;
  per episode its seed and ball count), the recorded `action` column is sent open loop at the dataset's fps (one
  action per control step), and what the twin does is compared with what the dataset holds. A branched coaching
  trial (it started from a twin state saved by the run's first trial) is replayed from the start: the first trial's
  actions up to the branch step, then its own.
- A demonstration dataset (no `action`): the robot replays the tool trajectory the camera tracked, open loop (the
  `--mode replay` baseline's actions), and the report says where and by how much the arm could not follow the
  person (`replay_demo.py`).

Frame t of a rollout pairs the observation the action was chosen from with the action (LeRobot's convention), so
the replayed state before step t is compared with the recorded `observation.state` of frame t: TCP position and
orientation error, joint error and wrench difference per frame, the first frame where one passes its bound
(`DIVERGENCE_BOUNDS`) and the skill active there, and the masses recorded vs replayed. On the machine that wrote the
dataset, every figure is exactly zero (the twin is deterministic; a test holds it to that).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import (
    ACTION,
    ACTION_NAMES,
    COACH_META_FILE,
    EVAL_META_FILE,
    OBS_STATE,
    REWARD,
    SELFEVAL_META_FILE,
    SKILL_INDEX,
    STATE_NAMES,
)
from ..errors import OneShotError

REPLAY_FORMAT = "oneshot-lerobot replay v1"
REPLAY_META_KEY = "replay"  # the key of `replay_meta` inside a rollout dataset's meta file
REPORT_FILE = "replay_report.json"
PLOT_FILE = "replay.png"
VIDEO_FILE = "replay_episode_{index}.mp4"
META_FILES = {"eval": EVAL_META_FILE, "selfeval": SELFEVAL_META_FILE, "coach": COACH_META_FILE}
GRAMS_PER_KG = 1000.0

JOINTS = slice(0, 7)  # observation.state: joints (rad), TCP position (m), TCP quaternion (w first), wrench (N, N m)
TCP_POS = slice(7, 10)
TCP_QUAT = slice(10, 14)
WRENCH = slice(14, 20)
FORCE = slice(14, 17)
# a replay "diverges" where one of these is passed (what is visible on the robot: a millimetre, half a degree, a
# hundredth of a radian at a joint, a newton at the wrist)
DIVERGENCE_BOUNDS = {"tcp_pos_m": 1e-3, "tcp_angle_rad": math.radians(0.5), "joint_rad": 1e-2, "force_n": 1.0}


class ReplayError(OneShotError, ValueError):
    """A dataset or an episode that cannot be replayed (not a dataset, no metadata the twin needs): one line."""


def replay_meta(twin_cfg, *, container_shift_m: float, max_steps: int) -> dict[str, Any]:
    """What a rollout dataset stores (under REPLAY_META_KEY of its meta file) so that its episodes can be re-run on
    the same twin: the nominal twin's full config (the containers' nominal places, camera, physics), the suite's
    container shift and step limit. (Every action the twin received is a frame of the episode, a trial's still hold
    for weighing included.)"""
    from ..twin.config import config_to_dict

    return {"format": REPLAY_FORMAT, "twin": config_to_dict(twin_cfg), "container_shift_m": float(container_shift_m),
            "max_steps": int(max_steps)}


# ---------------------------------------------------------------------------------------------- reading
@dataclass
class RecordedEpisode:
    """One rollout episode as the dataset holds it, and what the twin needs to run it again."""

    root: str
    kind: str  # eval | selfeval | coach
    index: int
    fps: float
    seed: int
    n_balls: int
    twin: dict  # twin.config.config_to_dict of the nominal twin
    container_shift_m: float
    max_steps: int
    states: np.ndarray  # (T, 20) observation.state
    actions: np.ndarray  # (T, 13) action
    rewards: np.ndarray | None  # (T,) next.reward, g delivered per step (eval datasets)
    skills: np.ndarray  # (T,) skill.index
    vocabulary: list[str]
    recorded: dict[str, float]  # masses the dataset's metadata records, g (what it has of scooped/transferred/spilled)
    prefix_actions: np.ndarray = field(default_factory=lambda: np.zeros((0, 13), np.float32))  # a branch's start
    has_video: bool = False


def dataset_kind(root: Path) -> str:
    """eval | selfeval | coach | demo, from the project's metadata files; a folder that is not a LeRobot dataset is
    refused with the reader's line."""
    from ..constants import CONVERSION_FILE
    from ..dataset_io.reading import DatasetError, open_metadata

    try:
        meta = open_metadata(root)
    except DatasetError as exc:
        raise ReplayError(str(exc)) from None
    for kind, rel in META_FILES.items():
        if (root / rel).is_file():
            return kind
    if ACTION not in meta.features and (root / CONVERSION_FILE).is_file():
        return "demo"
    raise ReplayError(f"{root}: a LeRobot dataset, but not one this project wrote (none of "
                      f"{', '.join(META_FILES.values())} or {CONVERSION_FILE}): only its own datasets can be replayed")


def _meta_file(root: Path, kind: str) -> dict:
    from ..dataset_io.reading import DatasetError, read_meta_json

    try:
        return read_meta_json(root, META_FILES[kind])
    except DatasetError as exc:
        raise ReplayError(str(exc)) from None


def _replay_fields(root: Path, kind: str, meta: dict) -> dict:
    fields = meta.get(REPLAY_META_KEY)
    where = f"{root / META_FILES[kind]}"
    if not isinstance(fields, dict):
        raise ReplayError(f"{where}: no {REPLAY_META_KEY!r} entry (the twin config, container shift and step limit): "
                          "the dataset was written before replay existed; run the eval / self-eval / coach again")
    for name in ("twin", "container_shift_m", "max_steps"):
        if name not in fields:
            raise ReplayError(f"{where}: {REPLAY_META_KEY}.{name} is missing: the twin cannot be rebuilt without it")
    return fields


def _episode_entries(kind: str, meta: dict) -> list[dict]:
    return list(meta.get("episodes" if kind == "eval" else "trials") or [])


def load_recorded(root: str | Path, episode: int) -> RecordedEpisode:
    """Episode `episode` of the rollout dataset at `root`, with the metadata the twin needs (ReplayError naming the
    missing field where it is not there)."""
    from ..dataset_io.reading import DatasetError, load_episode_table, open_metadata

    root = Path(root)
    kind = dataset_kind(root)
    if kind == "demo":
        raise ReplayError(f"{root}: a demonstration dataset (no {ACTION}): replay it with `replay_demo`")
    meta = _meta_file(root, kind)
    fields = _replay_fields(root, kind, meta)
    entries = _episode_entries(kind, meta)
    info = open_metadata(root)
    total = int(info.total_episodes)
    if not 0 <= episode < total:
        raise ReplayError(f"{root}: no episode {episode} (the dataset has {total}: 0..{total - 1})")
    if len(entries) != total:
        raise ReplayError(f"{root / META_FILES[kind]}: {len(entries)} episode entries for {total} episodes")
    entry = entries[episode]
    for name in ("seed", "n_balls"):
        if name not in entry:
            raise ReplayError(f"{root / META_FILES[kind]}: episode {episode} has no {name!r}: the twin cannot be "
                              "rebuilt without it")
    for key, names in ((ACTION, ACTION_NAMES), (OBS_STATE, STATE_NAMES)):
        shape = tuple(info.features.get(key, {}).get("shape") or ())
        if shape != (len(names),):
            raise ReplayError(f"{root}: {key} has shape {shape or 'none'}, the twin's is ({len(names)},): a dataset "
                              f"from another robot (robot_type {info.robot_type!r}) cannot be replayed on this twin")
    columns = [OBS_STATE, ACTION, SKILL_INDEX] + ([REWARD] if kind == "eval" else [])
    try:
        table = load_episode_table(root, episode, columns, meta=info)
    except DatasetError as exc:
        raise ReplayError(str(exc)) from None
    prefix = np.zeros((0, len(table[ACTION].iloc[0])), np.float32)
    if int(entry.get("first_step", 0)) > 0:
        prefix = _branch_prefix(root, entries, episode, entry, info)
    return RecordedEpisode(
        root=str(root), kind=kind, index=episode, fps=float(info.fps), seed=int(entry["seed"]),
        n_balls=int(entry["n_balls"]), twin=fields["twin"], container_shift_m=float(fields["container_shift_m"]),
        max_steps=int(fields["max_steps"]),
        states=np.stack(table[OBS_STATE].to_numpy()).astype(np.float32),
        actions=np.stack(table[ACTION].to_numpy()).astype(np.float32),
        rewards=_scalars(table[REWARD]).astype(np.float64) if kind == "eval" else None,
        skills=_scalars(table[SKILL_INDEX]).astype(np.int64),
        vocabulary=list(meta.get("skill_vocabulary") or []), recorded=_recorded_masses(kind, entry),
        prefix_actions=prefix, has_video=any(f.get("dtype") == "video" for f in info.features.values()))


def _scalars(column) -> np.ndarray:
    """A (1,)-shaped feature's column (LeRobot stores it as plain numbers, or as length-1 lists) as a flat array."""
    return np.asarray([np.asarray(v).reshape(-1)[0] for v in column.to_numpy()])


def _branch_prefix(root: Path, entries: list[dict], episode: int, entry: dict, info) -> np.ndarray:
    """The actions that brought the twin to a branched trial's saved state: the first `first_step` actions of the
    run's trial that started from the episode's start (same seed and balls) and saved it."""
    from ..dataset_io.reading import load_episode_table

    first_step = int(entry["first_step"])
    source = entry.get("branched_from")
    if source is None or not 0 <= int(source) < len(entries) or int(source) == episode:
        raise ReplayError(f"{root / META_FILES['coach']}: trial {episode} started at step {first_step} from a saved "
                          "state but says no valid 'branched_from' trial: its start cannot be rebuilt")
    parent = entries[int(source)]
    if (parent.get("seed"), parent.get("n_balls")) != (entry["seed"], entry["n_balls"]) or parent.get("first_step"):
        raise ReplayError(f"{root}: trial {episode} branched from trial {source}, which is not a full trial of the "
                          "same bed")
    actions = np.stack(load_episode_table(root, int(source), [ACTION], meta=info)[ACTION].to_numpy())
    if len(actions) < first_step:
        raise ReplayError(f"{root}: trial {source} has {len(actions)} frames, fewer than the {first_step} steps "
                          f"trial {episode} branched after")
    return actions[:first_step].astype(np.float32)


def _recorded_masses(kind: str, entry: dict) -> dict[str, float]:
    """What the dataset's metadata says the episode moved (ground truth at the time, g)."""
    if kind == "eval":
        return {k: float(entry[k]) for k in ("scooped_g", "transferred_g", "spilled_g") if entry.get(k) is not None}
    if kind == "selfeval":
        return {"scoop_g": GRAMS_PER_KG * float(entry["truth_scooped_kg"])} if "truth_scooped_kg" in entry else {}
    out = {}
    if "truth_delivered_kg" in entry:
        out["transferred_g"] = GRAMS_PER_KG * float(entry["truth_delivered_kg"])
    if "truth_spilled_kg" in entry:
        out["spilled_g"] = GRAMS_PER_KG * float(entry["truth_spilled_kg"])
    return out


# ---------------------------------------------------------------------------------------------- running
@dataclass(frozen=True)
class ReplayJob:
    """One episode to re-run (picklable: the arrays travel to the worker, not the dataset's path)."""

    recorded: RecordedEpisode
    video: bool = False


@dataclass
class ReplayOutcome:
    index: int
    states: np.ndarray  # (T, 20): the replayed state before each recorded action
    rewards: np.ndarray  # (T,) g delivered per step
    masses: dict[str, float]  # ground truth after the last action, g
    peak_scoop_g: float
    steps: int
    terminated: bool
    truncated: bool
    video: bytes | None  # the replayed camera view, one frame per dataset frame (mp4)
    wall_s: float


def describe_replay(job: ReplayJob) -> str:
    r = job.recorded
    return f"replay of {r.kind} episode {r.index} (seed {r.seed}, {r.n_balls} balls)"


def run_replay(job: ReplayJob) -> ReplayOutcome:
    """The runner's job function: rebuild the twin, send the recorded actions open loop, keep what it did."""
    import tempfile

    from ..twin.config import config_from_dict
    from ..twin.env import RENDER_ON_REQUEST, make_env
    from .runner import _pin_threads

    t0 = time.perf_counter()
    rec = job.recorded
    _pin_threads()
    cfg = config_from_dict(rec.twin).replace(n_balls=rec.n_balls)
    env = make_env(cfg, obs_type="pixels_agent_pos", container_shift=rec.container_shift_m,
                   max_episode_steps=rec.max_steps, render_policy=RENDER_ON_REQUEST)
    twin = env.unwrapped
    video = path = None
    try:
        obs, info = env.reset(seed=rec.seed)
        peak = float(info["ground_truth"]["mass"]["scoop"])
        terminated = truncated = False
        for action in rec.prefix_actions:
            obs, _, terminated, truncated, info = env.step(action)
            peak = max(peak, float(info["ground_truth"]["mass"]["scoop"]))
        if job.video:
            from .video import EpisodeVideo

            path = Path(tempfile.mkdtemp(prefix="oneshot-replay-")) / "replayed.mp4"
            video = EpisodeVideo(path, fps=rec.fps)
        n = len(rec.actions)
        states = np.full((n, len(STATE_NAMES)), np.nan, np.float32)
        rewards = np.zeros(n)
        steps = 0
        for t, action in enumerate(rec.actions):
            if terminated or truncated:
                break  # the recording ran on where the twin ended: the rest stays NaN and counts as divergence
            states[t] = obs["agent_pos"]
            if video is not None:
                video.add(twin.sim.render_rgb())
            obs, rewards[t], terminated, truncated, info = env.step(action)
            peak = max(peak, float(info["ground_truth"]["mass"]["scoop"]))
            steps += 1
        masses = {k: GRAMS_PER_KG * float(v) for k, v in info["ground_truth"]["mass"].items()}
    finally:
        if video is not None:
            video.close()
        env.close()
    data = path.read_bytes() if path is not None and path.is_file() else None
    if path is not None:
        import shutil

        shutil.rmtree(path.parent, ignore_errors=True)
    return ReplayOutcome(rec.index, states, rewards, masses, GRAMS_PER_KG * peak, steps, bool(terminated),
                         bool(truncated), data, time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------- comparing
def quaternion_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between quaternions row by row (q and -q are the same turn). From the chord between them, not
    arccos of their dot product as `geometry.rotation_angle` (which the skills and the env use, so its rounding is part
    of their behaviour): exactly 0 for equal rows, where arccos reads ~1e-8 rad, and accurate for small angles."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    chord = np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    return 4.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0))


def divergence(recorded: np.ndarray, replayed: np.ndarray) -> dict[str, np.ndarray]:
    """Per frame: TCP position error (m), TCP orientation error (rad), the largest joint error (rad), the wrench
    difference (force N, torque N m). A frame the replay did not reach (NaN) is infinitely far."""
    rec, rep = recorded.astype(np.float64), replayed.astype(np.float64)
    out = {"tcp_pos_m": np.linalg.norm(rep[:, TCP_POS] - rec[:, TCP_POS], axis=1),
           "tcp_angle_rad": quaternion_angle(rep[:, TCP_QUAT], rec[:, TCP_QUAT]),
           "joint_rad": np.max(np.abs(rep[:, JOINTS] - rec[:, JOINTS]), axis=1),
           "force_n": np.linalg.norm(rep[:, FORCE] - rec[:, FORCE], axis=1),
           "torque_nm": np.linalg.norm(rep[:, 17:20] - rec[:, 17:20], axis=1)}
    missing = ~np.all(np.isfinite(rep), axis=1)
    for v in out.values():
        v[missing] = np.inf
    return out


def first_divergence(curves: dict[str, np.ndarray], bounds: dict[str, float] = DIVERGENCE_BOUNDS) -> int | None:
    """The first frame where any bounded figure passes its bound (None: the replay stayed within every bound)."""
    over = np.zeros(len(next(iter(curves.values()))), bool)
    for name, bound in bounds.items():
        over |= curves[name] > bound
    hits = np.flatnonzero(over)
    return int(hits[0]) if hits.size else None


def stored(rewards: np.ndarray) -> np.ndarray:
    """Replayed rewards as the dataset stores them (float32 `next.reward`), so equal means bit-identical."""
    return rewards.astype(np.float32).astype(np.float64)


def episode_report(rec: RecordedEpisode, out: ReplayOutcome) -> dict[str, Any]:
    """The comparison of one episode: maxima and medians of each curve, the first divergence and its skill, masses
    recorded vs replayed."""
    curves = divergence(rec.states, out.states)
    first = first_divergence(curves)
    skill = None
    if first is not None:
        k = int(rec.skills[first])
        skill = rec.vocabulary[k] if 0 <= k < len(rec.vocabulary) else None
    replayed = {"scoop_g": out.masses.get("scoop", 0.0), "transferred_g": out.masses.get("target", 0.0),
                "spilled_g": out.masses.get("spilled", 0.0), "peak_scoop_g": out.peak_scoop_g}
    if rec.kind == "eval":
        replayed["scooped_g"] = out.peak_scoop_g  # the eval's "scooped" is the most the scoop held
    masses = {name: {"recorded": round(value, 3), "replayed": round(replayed[name], 3),
                     "difference": round(replayed[name] - value, 3)}
              for name, value in rec.recorded.items() if name in replayed}
    reward = None
    if rec.rewards is not None:
        replayed_rewards = stored(out.rewards)
        reward = {"recorded_sum_g": float(rec.rewards.sum()), "replayed_sum_g": float(replayed_rewards.sum()),
                  "max_abs_difference_g": float(np.max(np.abs(replayed_rewards - rec.rewards)))
                  if len(rec.rewards) else 0.0}
    return {
        "episode_index": rec.index, "kind": rec.kind, "seed": rec.seed, "n_balls": rec.n_balls,
        "frames": int(len(rec.actions)), "steps_replayed": out.steps, "prefix_steps": int(len(rec.prefix_actions)),
        "max": {k: float(np.max(v)) if len(v) else 0.0 for k, v in curves.items()},
        "median": {k: float(np.median(v)) if len(v) else 0.0 for k, v in curves.items()},
        "bounds": DIVERGENCE_BOUNDS, "first_divergent_frame": first,
        "first_divergent_time_s": None if first is None else round(first / rec.fps, 4),
        "skill_at_divergence": skill, "masses_g": masses, "reward": reward,
        "exact": bool(np.array_equal(rec.states, out.states)
                      and (rec.rewards is None or np.array_equal(rec.rewards, stored(out.rewards)))),
        "terminated": out.terminated, "truncated": out.truncated, "wall_s": round(out.wall_s, 2),
    }, curves


# ---------------------------------------------------------------------------------------------- the command
@dataclass
class ReplayResult:
    out: Path
    report: dict[str, Any]

    def lines(self) -> list[str]:
        rep = self.report
        lines = [f"replayed {len(rep['episodes'])} {rep['kind']} episode(s) of {rep['dataset']} on the twin "
                 f"({rep['wall_s']:.1f} s)"]
        for ep in rep["episodes"]:
            m = ep["max"]
            head = (f"  episode {ep['episode_index']}: {ep['frames']} frames, max TCP error {1000 * m['tcp_pos_m']:.3g} "
                    f"mm, {math.degrees(m['tcp_angle_rad']):.3g} deg, joints {m['joint_rad']:.3g} rad, force "
                    f"{m['force_n']:.3g} N")
            lines.append(head + ("  (exactly zero: bit-identical)" if ep["exact"] else ""))
            if ep["first_divergent_frame"] is not None:
                lines.append(f"    diverges from frame {ep['first_divergent_frame']} "
                             f"({ep['first_divergent_time_s']} s, skill {ep['skill_at_divergence'] or '-'})")
            for name, v in ep["masses_g"].items():
                lines.append(f"    {name}: recorded {v['recorded']:.1f} g, replayed {v['replayed']:.1f} g")
        lines.append(f"report: {self.out / REPORT_FILE}; plot: {self.out / PLOT_FILE}")
        for v in rep.get("videos", []):
            lines.append(f"video (recorded | replayed): {v}")
        return lines


def parse_episodes(spec: str | None, total: int, root: Path) -> list[int]:
    """`--episode K`, `--episodes K1,K2` or `--all` (spec None = all) -> episode indices, each checked."""
    if spec is None:
        return list(range(total))
    try:
        wanted = [int(x) for x in str(spec).split(",") if x.strip() != ""]
    except ValueError:
        raise ReplayError(f"--episodes {spec!r}: give episode indices such as 0 or 0,2") from None
    if not wanted:
        raise ReplayError(f"--episodes {spec!r}: no episode given")
    bad = [k for k in wanted if not 0 <= k < total]
    if bad:
        raise ReplayError(f"{root}: no episode {bad[0]} (the dataset has {total}: 0..{total - 1})")
    return list(dict.fromkeys(wanted))


def replay(dataset: str | Path, out: str | Path, *, episodes: str | None = "0", video: bool = False,
           runner=None, overwrite: bool = False, progress: bool = True) -> ReplayResult:
    """Replay `episodes` of `dataset` into `out` (report, plot, videos); see the module doc."""
    from .. import __version__
    from .._util import json_default
    from ..outputs import atomic_output, refuse_existing
    from ..parallel import run_jobs
    from .runner import _worker_init

    t0 = time.perf_counter()
    root = Path(dataset)
    out = Path(out)
    refuse_existing(out, overwrite=overwrite, what="output")
    kind = dataset_kind(root)
    if kind == "demo":
        from .replay_demo import replay_demo

        return replay_demo(root, out, episodes=episodes, video=video, overwrite=overwrite, progress=progress)
    from ..dataset_io.reading import open_metadata

    total = int(open_metadata(root).total_episodes)
    indices = parse_episodes(episodes, total, root)
    recorded = [load_recorded(root, k) for k in indices]
    outcomes = run_jobs(run_replay, [ReplayJob(r, video) for r in recorded], runner, describe=describe_replay,
                        init=_worker_init, progress=progress, desc="replay", unit="ep")
    with atomic_output(out, overwrite=overwrite, what="output") as staging:
        staging.mkdir()
        reports, curves = [], []
        for rec, outcome in zip(recorded, outcomes):
            rep, curve = episode_report(rec, outcome)
            reports.append(rep)
            curves.append((rec, curve))
        videos = []
        if video:
            for rec, outcome in zip(recorded, outcomes):
                name = VIDEO_FILE.format(index=rec.index)
                if outcome.video is not None and side_by_side(rec, outcome.video, staging / name):
                    videos.append(str(out.resolve() / name))
        report = {"format": REPLAY_FORMAT, "tool": f"oneshot-lerobot {__version__}", "dataset": str(root.resolve()),
                  "kind": kind, "episodes": reports, "videos": videos,
                  "all_exact": all(r["exact"] for r in reports), "wall_s": round(time.perf_counter() - t0, 2),
                  "divergence_sources": "the twin is deterministic on one machine and MuJoCo version; another CPU, "
                                        "BLAS or MuJoCo build may round differently and the granular bed amplifies "
                                        "it (see the README)"}
        (staging / REPORT_FILE).write_text(json.dumps(report, indent=1, default=json_default))
        plot_replay(staging / PLOT_FILE, curves)
    return ReplayResult(out, report)


def side_by_side(rec: RecordedEpisode, replayed_mp4: bytes, path: Path) -> bool:
    """recorded | replayed, frame by frame (the recorded camera where the dataset has video, else the replayed view
    alone); streamed, never holding the episode in memory. False where there was nothing to film."""
    import io

    import av

    from .video import EpisodeVideo

    recorded_frames = recorded_rgb(rec.root, rec.index) if rec.has_video else None
    with av.open(io.BytesIO(replayed_mp4)) as container, EpisodeVideo(path, fps=rec.fps) as video:
        for frame in container.decode(video=0):
            right = frame.to_ndarray(format="rgb24")
            if recorded_frames is not None:
                left = next(recorded_frames, None)
                if left is None:
                    left = np.zeros_like(right)
                h = min(left.shape[0], right.shape[0])
                right = np.concatenate([left[:h, : right.shape[1]], right[:h]], axis=1)
            video.add(right)
        return video.frames > 0


def recorded_rgb(root: str | Path, episode: int):
    """The camera frames an episode of the dataset at `root` recorded, in order (for the side-by-side videos)."""
    from ..perception.frames import episode_source, iter_rgb

    for _, rgb in iter_rgb(episode_source(root, episode)):
        yield rgb


def plot_replay(path: Path, curves: Sequence[tuple[RecordedEpisode, dict[str, np.ndarray]]]) -> Path:
    """Per episode: TCP position (mm) and orientation (deg) error, joint error and force difference along the
    frames, the bounds dashed, the recorded skills as bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (("tcp_pos_m", 1000.0, "TCP position error (mm)"), ("tcp_angle_rad", math.degrees(1), "TCP angle (deg)"),
              ("joint_rad", 1.0, "max joint error (rad)"), ("force_n", 1.0, "force difference (N)"))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.0 * len(panels) + 0.6), sharex=True, squeeze=False)
    for rec, curve in curves:
        t = np.arange(len(rec.actions)) / rec.fps
        for ax, (name, scale, label) in zip(axes[:, 0], panels):
            y = np.where(np.isfinite(curve[name]), curve[name] * scale, np.nan)
            ax.plot(t, y, lw=1.0, label=f"episode {rec.index}")
            ax.axhline(DIVERGENCE_BOUNDS.get(name, np.nan) * scale, color="k", ls="--", lw=0.8)
            ax.set_ylabel(label, fontsize=8)
    rec0 = curves[0][0] if curves else None
    if rec0 is not None and len(rec0.skills):
        t = np.arange(len(rec0.skills)) / rec0.fps
        changes = np.flatnonzero(np.diff(rec0.skills)) + 1
        starts = np.concatenate([[0], changes])
        ends = np.concatenate([changes, [len(rec0.skills)]])
        for k, (a, b) in enumerate(zip(starts, ends)):
            idx = int(rec0.skills[a])
            name = rec0.vocabulary[idx] if 0 <= idx < len(rec0.vocabulary) else "-"
            for ax in axes[:, 0]:
                ax.axvspan(t[a], t[min(b, len(t) - 1)], color=f"C{k % 10}", alpha=0.06, lw=0)
            axes[0, 0].text(t[a], 1.01, name, transform=axes[0, 0].get_xaxis_transform(), fontsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle("replayed vs recorded (dashed: divergence bounds)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
