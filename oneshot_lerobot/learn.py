"""`oneshot learn`: one demonstration episode of a LeRobot dataset -> a policy folder with the skill sequence.

Stages: poses of the tool and the objects (RGB-D perception, or the dataset's ground truth for comparison) ->
contact features -> PIKs -> segments -> skill classes -> the sequence Pi, written with the tracked poses, the
trained classifier and a timeline plot. The folder is written to a temporary sibling and renamed at the end, so a
failure leaves no policy folder behind.

With `bc_dataset`, the demonstration is also written as a behaviour-cloning LeRobot dataset (`bc_dataset.py`: the
tracked tool pose as `observation.state`, the next pose as the twin's `action`, the learned segments per frame), from
the finished policy folder, before that folder is renamed into place: a failure while writing either leaves
neither behind.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from ._util import json_default_lenient
from .errors import OneShotError
from .outputs import atomic_output, refuse_existing
from .policies.oneshot import policy_folder as pf
from .resources import TWIN_OBJECTS

DEFAULT_OBJECTS = TWIN_OBJECTS  # the twin cell's object database, shipped with the package
POSE_SOURCES = ("perception", "ground_truth")
GT_MASSES_KEY = "ground_truth.masses"  # kg of balls per region (the twin's recipe), for comparison only
GT_KEYS = {"tool": "ground_truth.scoop_pose", "source": "ground_truth.source_pose", "target": "ground_truth.target_pose"}


class LearnError(OneShotError, ValueError):
    """Bad input to `learn` (not a dataset, no depth or intrinsics, objects that do not match): one line."""


@dataclass
class EpisodeData:
    root: Path
    episode: int
    fps: float
    table: Any  # pandas DataFrame of the episode's non-video columns
    conversion: dict
    features: dict


def load_episode(root: Path, episode: int) -> EpisodeData:
    """An episode's non-video columns (no video decoding) with the dataset's metadata, through the project's one
    dataset reader (`dataset_io.reading`, on LeRobot's `LeRobotDatasetMetadata`)."""
    from .constants import CONVERSION_FILE
    from .dataset_io.reading import load_episode_table, open_metadata, read_meta_json

    root = Path(root)
    meta = open_metadata(root)
    total = int(meta.total_episodes)
    if not 0 <= episode < total:
        raise LearnError(f"{root}: episode {episode} does not exist (the dataset has {total}: 0..{total - 1})")
    table = load_episode_table(root, episode, meta=meta)
    conversion = read_meta_json(root, CONVERSION_FILE, required=False) or {}
    return EpisodeData(root, episode, float(meta.fps), table, conversion, dict(meta.features))


def ground_truth_poses(ep: EpisodeData) -> dict[str, np.ndarray]:
    missing = [k for k in GT_KEYS.values() if k not in ep.table.columns]
    if missing:
        raise LearnError(f"{ep.root}: no ground-truth column {missing[0]} (only twin recordings carry ground truth)")
    return {name: np.stack(ep.table[key].to_numpy()).astype(float) for name, key in GT_KEYS.items()}


def ground_truth_carried_kg(ep: EpisodeData, container: str = "target") -> float | None:
    """What the demonstration left in `container` at its end (kg), from the dataset's ground truth when it has
    it (`ground_truth.masses`, twin recordings): only to print beside the robot's own estimate, never used."""
    feature = ep.features.get(GT_MASSES_KEY)
    if feature is None or GT_MASSES_KEY not in ep.table.columns:
        return None
    names = list(feature.get("names") or [])
    if container not in names:
        return None
    last = np.asarray(ep.table[GT_MASSES_KEY].iloc[-1], dtype=float).reshape(-1)
    return float(last[names.index(container)])


def ground_truth_phases(ep: EpisodeData) -> list[str] | None:
    if "ground_truth.phase" not in ep.table.columns:
        return None
    vocab = ep.conversion.get("categories", {}).get("ground_truth.phase")
    if not vocab:
        return None
    return [vocab[int(v)] if 0 <= int(v) < len(vocab) else "?" for v in ep.table["ground_truth.phase"]]


@dataclass
class LearnResult:
    out: Path
    skills: list[str]
    truth: list[str] | None
    report: dict
    bc_dataset: Path | None = None

    def lines(self) -> list[str]:
        out = [f"policy folder: {self.out}", "skill sequence (inferred):    " + " -> ".join(self.skills)]
        if self.truth is not None:
            out.append("skill sequence (ground truth): " + " -> ".join(self.truth)
                       + ("   [match]" if self.truth == self.skills else "   [DIFFERENT]"))
        r = self.report
        out.append("segments: " + ", ".join(f"{s['skill']} {s['t_start_s']:.2f}-{s['t_end_s']:.2f} s" for s in r["segments"]))
        if "boundary_error_frames" in r:
            out.append(f"against ground truth: boundary error median {r['boundary_error_frames']['median']:.1f} frames, "
                       f"frame F1 {r['frame_f1']:.3f}")
        out.append(f"classifier: decision tree, cross-validated accuracy {r['classifier']['cv_accuracy']:.3f} on "
                   f"{r['classifier']['n_examples']} a priori examples")
        carried = (r.get("demo_goal") or {}).get("carried")
        if carried:
            line = (f"demonstrated quantity (s*, from the depth after the pour): {carried['grains']:.1f} grains = "
                    f"{1000 * carried['mass_kg']:.1f} g")
            if r.get("carried_truth_kg") is not None:
                line += f" (the dataset's ground truth: {1000 * r['carried_truth_kg']:.1f} g)"
            out.append(line)
        out.append(f"timeline plot: {self.out / pf.TIMELINE_FILE}")
        if self.bc_dataset is not None:
            bc = r["bc_dataset"]
            out.append(f"behaviour-cloning dataset: {self.bc_dataset} ({bc['frames']} frames at {bc['fps']} fps, "
                       f"written in {bc['seconds']:.1f} s)")
        return out


def learn(dataset: Path, out: Path, *, episode: int = 0, objects: Path | None = None, poses: str = "perception",
          overwrite: bool = False, progress: bool = True, bc_dataset: Path | None = None) -> LearnResult:
    from .pik.classifier import SkillClassifier
    from .pik.infer import PHASE_TO_SKILL, boundary_errors, frame_f1, infer_skills

    t0 = time.perf_counter()
    out = Path(out)
    refuse_existing(out, overwrite=overwrite, what="policy folder")
    if bc_dataset is not None:
        from .bc_dataset import OUTPUT_WHAT

        bc_dataset = Path(bc_dataset)
        bc_path, policy_path = bc_dataset.resolve(), out.resolve()
        if bc_path == policy_path or policy_path in bc_path.parents or bc_path in policy_path.parents:
            raise LearnError(f"--bc-dataset {bc_dataset} and the policy folder {out} overlap: choose paths side by "
                             "side (e.g. out/policy and out/policy_bc)")
        refuse_existing(bc_dataset, overwrite=overwrite, what=OUTPUT_WHAT)  # before minutes of perception
    if poses not in POSE_SOURCES:
        raise LearnError(f"poses={poses!r}: choose one of {', '.join(POSE_SOURCES)}")
    ep = load_episode(Path(dataset), episode)
    objects_path = Path(objects) if objects else DEFAULT_OBJECTS
    from .perception.objects import load_objects

    db = load_objects(objects_path)
    geometry = _container_geometry(db)
    tracked = None
    if poses == "perception":
        tracked = _track(ep, db)
        tool, containers = _tracked_poses(tracked, db, geometry)
    else:
        _tool_id(db)
        gt = ground_truth_poses(ep)
        unknown = [k for k in geometry if k not in gt]
        if unknown:
            raise LearnError(f"{objects_path}: container {unknown[0]} has no ground-truth column in {ep.root}")
        tool, containers = gt["tool"], {k: gt[k] for k in geometry}
    classifier = SkillClassifier.train()
    inference = infer_skills(tool, containers, geometry, ep.fps, classifier)
    phases = ground_truth_phases(ep)
    truth = None
    report: dict[str, Any] = {
        "tool": f"oneshot-lerobot {__version__}",
        "dataset": str(Path(dataset).resolve()),
        "episode_index": episode,
        "poses": poses,
        "fps": ep.fps,
        "frames": inference.features.n,
        "objects": str(objects_path),
        "keypoints": [k.__dict__ for k in inference.keypoints],
        "segments": [{"skill": s.skill, "t_start_s": round(s.segment.start / ep.fps, 3),
                      "t_end_s": round(s.segment.end / ep.fps, 3), **s.segment.as_dict()}
                     for s in inference.steps if s.segment is not None],
        "classifier": {"type": "sklearn DecisionTreeClassifier", "cv_accuracy": classifier.cv_accuracy,
                       "cv_std": classifier.cv_std, "n_examples": classifier.n_examples},
        "warnings": inference.warnings,
    }
    if phases is not None:
        truth_frames = [PHASE_TO_SKILL.get(p, p) for p in phases]
        bounds = [i for i in range(1, len(truth_frames)) if truth_frames[i] != truth_frames[i - 1]]
        truth = [truth_frames[0]] + [truth_frames[i] for i in bounds]
        errors = boundary_errors([s.start for s in inference.segments[1:]], bounds)
        report["ground_truth_sequence"] = truth
        report["boundary_error_frames"] = {"median": float(np.median(errors)) if errors else 0.0, "each": errors}
        report["frame_f1"] = frame_f1(inference.frame_labels(), truth_frames)
    if tracked is not None:
        report["tracking"] = tracked.summary() if hasattr(tracked, "summary") else {}
    sequence = inference.sequence(episode, task=ep.conversion.get("task"), pose_source=poses)
    camera_model = _camera(ep)
    camera = camera_model.to_dict()
    goal = demo_goal(Path(dataset), episode, camera_model, db, containers)
    report["demo_goal"] = goal
    carried_truth = ground_truth_carried_kg(ep, (goal.get("carried") or {}).get("container", "target"))
    if carried_truth is not None:
        report["carried_truth_kg"] = carried_truth
    with atomic_output(out, overwrite=overwrite, what="policy folder") as staging:
        staging.mkdir()
        pf.write_skill_sequence(staging, sequence)
        pf.write_tracked_poses(staging, tool, containers, psi=inference.features.psi, phi=inference.features.phi,
                               fps=ep.fps)
        classifier.save(staging / pf.CLASSIFIER_FILE)
        (staging / pf.CLASSIFIER_TEXT_FILE).write_text(classifier.describe())
        shutil.copy(objects_path, staging / pf.OBJECTS_FILE)
        pf.write_camera(staging, camera)
        pf.write_demo_goal(staging, goal)
        if tracked is not None and hasattr(tracked, "save"):
            tracked.save(staging / pf.TRACKING_DIR)
        report["seconds"] = round(time.perf_counter() - t0, 2)
        _write_report(staging, report)
        from .pik.timeline import plot_timeline

        plot_timeline(staging / pf.TIMELINE_FILE, inference, ep, truth_frames=[PHASE_TO_SKILL.get(p, p) for p in phases]
                      if phases else None)
        _write_lerobot_files(staging)
        if bc_dataset is not None:
            from .bc_dataset import write_bc_dataset

            bc = write_bc_dataset(staging, Path(dataset), bc_dataset, episode=episode, overwrite=overwrite,
                                  policy_label=out)
            report["bc_dataset"] = bc.summary()
            _write_report(staging, report)
    return LearnResult(out, inference.skills, truth, report, bc_dataset)


def _write_report(folder: Path, report: dict) -> None:
    (folder / pf.LEARN_REPORT_FILE).write_text(json.dumps(report, indent=1, default=json_default_lenient))


def demo_goal(dataset: Path, episode: int, camera, db, containers: dict[str, np.ndarray]) -> dict[str, Any]:
    """What the robot saw the person carry into the target (s* of self-evaluation) and the bed's surface height in
    the source, from the demonstration's depth (`perception.quantity`); each None, with the reason, where the
    depth cannot tell (e.g. a container never seen)."""
    from .perception.quantity import QuantityError, bed_surface_height, demo_depth_frames, estimate_carried

    goal: dict[str, Any] = {"carried": None, "bed_surface_m": None, "notes": []}
    frames = demo_depth_frames(dataset, episode)
    for role, key in (("target", "carried"), ("source", "bed_surface_m")):
        if role not in containers or role not in db:
            goal["notes"].append(f"no {role} container in the object database: {key} unknown")
            continue
        try:
            if key == "carried":
                goal[key] = estimate_carried(frames, camera, containers[role], db[role].dimensions).to_json()
            else:
                goal[key] = round(bed_surface_height(frames, camera, containers[role], db[role].dimensions), 5)
        except QuantityError as exc:
            goal["notes"].append(f"{key}: {exc}")
    return goal


def _write_lerobot_files(folder: Path) -> None:
    """LeRobot's side of the policy folder (config.json, model.safetensors, the processor pipelines), written by
    `OneShotPolicy` itself so the folder loads with `OneShotPolicy.from_pretrained` and runs in `lerobot-eval`.
    Building the policy also builds its skill runtime: a folder the runtime could not run is refused here."""
    from .policies.oneshot.configuration_oneshot import OneShotConfig
    from .policies.oneshot.modeling_oneshot import OneShotPolicy

    OneShotPolicy(OneShotConfig(device="cpu"), policy_folder=folder).save_pretrained(folder)


def _container_geometry(db) -> dict:
    """Containers of the object database, as contact detection needs them."""
    from .pik.features import ContainerGeometry

    out = {}
    for o in db:
        if o.object_class == "container":
            d = o.dimensions
            out[o.id] = ContainerGeometry(o.id, (d["inner_length"], d["inner_width"], d["inner_height"]))
    if not out:
        raise LearnError(f"{db.source}: the object database has no container: nothing to interact with")
    return out


def _camera(ep: EpisodeData):
    from .perception.camera import CameraModel
    from .perception.errors import PerceptionError

    try:
        return CameraModel.from_conversion(ep.root)
    except PerceptionError as exc:
        raise LearnError(str(exc)) from None


def _tool_id(db) -> str:
    tools = [o.id for o in db if o.object_class == "tool"]
    if len(tools) != 1:
        raise LearnError(f"{db.source}: the object database needs exactly one tool (the object in hand), has {tools}")
    return tools[0]


def _track(ep: EpisodeData, db):
    from .perception.tracker import track_episode

    return track_episode(ep.root, db, ep.episode)


def _tracked_poses(tracked, db, geometry) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    tool = _tool_id(db)
    return tracked[tool].poses, {name: tracked[name].poses for name in geometry}

