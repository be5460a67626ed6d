"""The evaluation itself: plan the suite's episodes, run them, write eval_info.json, the rollout dataset, videos
and the plot into `--out`, whole or not at all (`outputs.atomic_output`).

The containers start where they stood in the demonstration (the median of the demo's tracked container poses in the
policy folder's `tracked_poses.npz`) and each episode moves each of them by up to the suite's `container_shift_m`
per axis; the ball count is drawn per episode from the suite's range.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import DEFAULT_TASK, POLICY_MODES
from ..outputs import atomic_output, refuse_existing
from ..parallel import DEFAULT_BACKEND, RunnerConfig, default_workers
from ..policies.oneshot import policy_folder as pf
from .runner import EvalError
from .suite import EvalSuite, load_suite

ROLLOUTS_DIR = "rollouts"
VIDEOS_DIR = "videos"
PARTS_DIR = "_episodes"
DEFAULT_VIDEOS = 2
EVAL_META_FORMAT = "oneshot-lerobot eval rollouts v1"


@dataclass
class EvalResult:
    out: Path
    info: dict[str, Any]

    @property
    def pc_success(self) -> float:
        return float(self.info["aggregated"]["pc_success"])

    def lines(self) -> list[str]:
        from .report import summary_lines

        return summary_lines(self.info, self.out)


CONTAINER_ROLES = ("source", "target")


class UntrackedContainer(LookupError):
    """A container with no tracked (x, y) to place the twin's at."""

    def __init__(self, role: str) -> None:
        super().__init__(role)
        self.role = role


def place_containers(cfg, tracks: dict[str, np.ndarray]):
    """`cfg` with each container at the median (x, y) of its tracked poses (rows x y z ...; NaN where lost), rounded
    to the micrometre; `UntrackedContainer` for one never seen."""
    import dataclasses

    placed = {}
    for role in CONTAINER_ROLES:
        track = tracks.get(role)
        if track is None or track.ndim != 2 or track.shape[1] < 2 or not np.isfinite(track[:, :2]).any():
            raise UntrackedContainer(role)
        xy = np.nanmedian(np.asarray(track, dtype=float)[:, :2], axis=0)
        placed[role] = dataclasses.replace(getattr(cfg, role), position=(round(float(xy[0]), 6),
                                                                         round(float(xy[1]), 6)))
    return cfg.replace(**placed)


def nominal_twin(policy_dir: Path):
    """The twin as the demonstration saw it: containers at the median of the demo's tracked poses (x, y), the camera
    of the demo (size and focal lengths from `camera.json`, so the policy perceives with the model it learned)."""
    import dataclasses

    from ..twin.config import TwinConfig

    policy_dir = Path(policy_dir)
    poses_path = policy_dir / pf.TRACKED_POSES_FILE
    if not poses_path.is_file():
        raise EvalError(f"{policy_dir} is not a policy folder (no {pf.TRACKED_POSES_FILE}): pass the folder "
                        "`oneshot learn` wrote (e.g. out/demo/policy)")
    tracks = pf.tracked_objects(pf.read_tracked_poses(policy_dir))
    try:
        cfg = place_containers(TwinConfig(), tracks)
    except UntrackedContainer as exc:
        raise EvalError(f"{poses_path}: no tracked pose of the {exc.role} container ({pf.OBJECT_PREFIX}{exc.role}): "
                        "the demo's container positions are unknown; re-run `oneshot learn` on a demo where both are "
                        "seen") from None
    if (policy_dir / pf.CAMERA_FILE).is_file():
        cam = pf.read_camera(policy_dir)
        try:
            K = np.asarray(cam["K"], dtype=float).reshape(3, 3)
            cfg = cfg.replace(camera=dataclasses.replace(cfg.camera, width=int(cam["width"]),
                                                         height=int(cam["height"]),
                                                         fx=float(K[0, 0]), fy=float(K[1, 1])))
        except (KeyError, ValueError, TypeError) as exc:
            raise EvalError(f"{policy_dir / pf.CAMERA_FILE} is malformed ({exc}): re-run `oneshot learn`") from None
    return cfg.validate()


def _policy_mode(policy_dir: Path, mode: str | None) -> str:
    if mode is not None:
        if mode not in POLICY_MODES:
            raise EvalError(f"--mode {mode!r}: choose one of {', '.join(POLICY_MODES)}")
        return mode
    return pf.policy_mode(policy_dir)


RUNTIME_PHASES = ("perceive", "replay", "done")  # what a skill runtime reports outside the sequence's skills


def evaluate(policy: str | Path, out: str | Path, *, suite: EvalSuite | None = None, mode: str | None = None,
             workers: int | None = None, backend: str = DEFAULT_BACKEND, ray_address: str | None = None,
             videos: int = DEFAULT_VIDEOS, overwrite: bool = False,
             repo_id: str | None = None, progress: bool = True, rollouts: bool = True,
             policy_factory: Callable[[], Any] | None = None) -> EvalResult:
    """Run the evaluation and write its outputs into `out`. `policy_factory` (picklable, no arguments, returns a
    `runner.PolicyAdapter`) replaces the OneShotPolicy loader, e.g. to evaluate a scripted policy. `rollouts=False`
    skips the rollout dataset (metrics, videos and plot only: what a benchmark needs, ~2x faster on 2 cores)."""
    import functools

    from .. import __version__
    from .coaching import pour_goal_kg
    from .replay import REPLAY_META_KEY, replay_meta
    from .report import EVAL_INFO_FILE, PLOT_FILE, eval_info, plot_metrics
    from .rollout_dataset import EVAL_META_FILE, NO_SKILL, merge_rollouts, skill_vocabulary
    from .runner import EvalSetup, load_oneshot_policy, plan_episodes, quiet_libraries, run_episodes

    t0 = time.perf_counter()
    quiet_libraries()
    suite = suite or load_suite()
    policy_dir = Path(policy)
    out = Path(out)
    refuse_existing(out, overwrite=overwrite, what="output")
    if not policy_dir.is_dir():
        raise EvalError(f"policy folder {policy_dir} does not exist: pass the folder `oneshot learn` wrote "
                        "(e.g. out/demo/policy)")
    if policy_factory is None and not (policy_dir / pf.CONFIG_FILE).is_file():
        raise EvalError(f"{policy_dir} is not a policy folder (no {pf.CONFIG_FILE}): pass a folder written by "
                        "`oneshot learn` (PreTrainedPolicy.save_pretrained)")
    if videos < 0:
        raise EvalError(f"--videos {videos}: must be 0 or more")
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise EvalError(f"--workers {workers}: must be at least 1")
    runner = RunnerConfig(backend, workers, ray_address)
    effective_mode = _policy_mode(policy_dir, mode)
    twin = nominal_twin(policy_dir)
    sequence = pf.read_skill_sequence(policy_dir) if (policy_dir / pf.SKILL_SEQUENCE_FILE).is_file() else None
    seq_names = sequence.names if sequence is not None else []
    # the goal (kg) the policy's pour is metered to (a coached policy's, or `oneshot eval --goal-g`'s): each episode
    # is also scored against it; None for an open pour or a folder without a skill sequence
    goal_kg = pour_goal_kg(sequence) if sequence is not None else None
    vocab = tuple(skill_vocabulary([*seq_names, *RUNTIME_PHASES]))
    if policy_factory is None:
        policy_factory = functools.partial(load_oneshot_policy, str(policy_dir.resolve()), mode)
        policy_factory()  # fail fast, in this process, with the loader's own message
    task = DEFAULT_TASK
    repo_id = repo_id or f"local/{out.name}-rollouts"
    plans = plan_episodes(suite, videos)

    with atomic_output(out, overwrite=overwrite, what="output") as staging:
        staging.mkdir()
        setup = EvalSetup(twin_cfg=twin, suite=suite, policy_factory=policy_factory, skill_vocab=vocab,
                          repo_id=repo_id, task=task, rollouts=rollouts)
        parts_dir, videos_dir = staging / PARTS_DIR, staging / VIDEOS_DIR
        parts_dir.mkdir()
        videos_dir.mkdir()
        parts: dict[int, Path] = {}

        def unpack(index: int, outcome) -> None:  # as each episode arrives: its files to disk, not kept in memory
            part, _video = outcome.unpack(parts_dir, videos_dir)
            outcome.bundle = None
            if part is not None:
                parts[index] = part

        outcomes = run_episodes(plans, setup, runner=runner, progress=progress, on_result=unpack)
        final_videos = [str(out.resolve() / VIDEOS_DIR / o.video) for o in outcomes if o.video]
        provenance = {
            "tool": f"oneshot-lerobot {__version__}",
            "created_unix": round(time.time(), 3),
            "policy": str(policy_dir.resolve()),
            "mode": effective_mode,
            "suite": suite.to_dict(),
            "suite_description": suite.describe(),
            "workers": workers,
            "backend": runner.describe(),
            "nominal_source_xy_m": list(twin.source.position),
            "nominal_target_xy_m": list(twin.target.position),
            "camera": {"width": twin.camera.width, "height": twin.camera.height},
            "rollouts": {"root": ROLLOUTS_DIR, "repo_id": repo_id} if rollouts else None,
            "goal_kg": goal_kg,
        }
        info = eval_info([o.metrics for o in outcomes], final_videos, time.perf_counter() - t0, provenance)
        eval_meta = {
            "format": EVAL_META_FORMAT,
            "tool": provenance["tool"],
            "policy": provenance["policy"],
            "mode": effective_mode,
            "suite": suite.to_dict(),
            "skill_vocabulary": list(vocab),
            "no_skill_index": NO_SKILL,
            "unknown_skills_seen": sorted({s for o in outcomes for s in o.unknown_skills}),
            REPLAY_META_KEY: replay_meta(twin, container_shift_m=suite.container_shift_m,
                                         max_steps=suite.max_episode_steps),
            "episodes": [{"episode_index": i, "trial": o.metrics.index, **{k: v for k, v in e.items()
                          if k not in ("episode_ix", "video_path", "wall_s")},
                          "policy": provenance["policy"], "mode": effective_mode, "frames": o.frames}
                         for i, (o, e) in enumerate(zip(outcomes, info["per_episode"]))],
        }
        if rollouts:
            merge_rollouts([parts[i] for i in sorted(parts)], staging / ROLLOUTS_DIR, repo_id,
                           [o.histogram for o in outcomes], [o.image_stats for o in outcomes], eval_meta)
            info["oneshot"]["eval_meta"] = f"{ROLLOUTS_DIR}/{EVAL_META_FILE}"
        shutil.rmtree(staging / PARTS_DIR, ignore_errors=True)
        from .._util import json_default

        (staging / EVAL_INFO_FILE).write_text(json.dumps(info, indent=2, default=json_default))
        plot_metrics(staging / PLOT_FILE, info)
        if not final_videos:
            shutil.rmtree(staging / VIDEOS_DIR, ignore_errors=True)
    return EvalResult(out, info)
