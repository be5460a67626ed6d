"""The policy folder's schema, in one place: its file names, format versions, readers, writers and checks, and the
Q-table artefact (DESIGN.md section 3). `learn` writes through it, the skill runtime, `OneShotPolicy` and evaluation
read through it.

A policy folder `policies/<name>/`:

    config.json, model.safetensors                        LeRobot (`PreTrainedPolicy.save_pretrained`)
    policy_preprocessor*.json/.safetensors,
    policy_postprocessor*.json/.safetensors               LeRobot processor pipelines
    skill_sequence.json                                   the skill sequence Pi (`skills.spec.SkillSequence`)
    objects.yaml, camera.json, tracked_poses.npz          what the runtime perceives and re-targets with
    skill_classifier.joblib, skill_classifier.txt         the trained skill classifier (and its rules as text)
    learn_report.json, timeline.png                       how `learn` got there
    tracking/                                             perception's per-frame record of the demonstration
    qtables/<name>.npz + qtables/<name>.json              Q-table artefacts (one pair per table, see below)

Light on purpose: numpy and the standard library only (no torch, no LeRobot; huggingface_hub only inside
`resolve_policy_folder` for a hub repo id), so evaluation's light processes can read folders through it. The names
LeRobot and huggingface_hub own (config.json, model.safetensors, the processor names) are written out here and a
test checks they equal theirs.

**Q-table artefact**: `qtables/<name>.npz` holds the table (key `q`, float64, one axis per state variable then one
per action variable) and `qtables/<name>.json` its metadata (format QTABLE_FORMAT): the skill (class and index in
the sequence) and the tunable parameter it tunes, the state and action definitions (names, units, bounds, the
discrete values or the number of uniform bins), hyper-parameters, seed, number of episodes, the rollout dataset
(repo id / root, episode indices) that produced it, the creation time, the tool version and a content hash: sha256
over the canonical JSON of the metadata (keys sorted, no whitespace, the hash itself left out), a newline, and the
table's little-endian float64 bytes. The JSON file is written last: a table exists when its JSON does.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ... import __version__
from ...constants import POLICY_MODES, POLICY_TYPE
from ...errors import OneShotError, OutputExistsError
from ...skills.spec import SKILL_SEQUENCE_FORMAT, SkillSequence, SkillSpec, SkillSpecError

# ---------------------------------------------------------------------- names (one home)
SKILL_SEQUENCE_FILE = "skill_sequence.json"
TRACKED_POSES_FILE = "tracked_poses.npz"
CLASSIFIER_FILE = "skill_classifier.joblib"
CLASSIFIER_TEXT_FILE = "skill_classifier.txt"
LEARN_REPORT_FILE = "learn_report.json"
TIMELINE_FILE = "timeline.png"
OBJECTS_FILE = "objects.yaml"  # a copy of the object database `learn` used
CAMERA_FILE = "camera.json"  # the demo camera's intrinsics and extrinsics: the policy perceives with the same model
DEMO_GOAL_FILE = "demo_goal.json"  # what the robot saw the person carry (s* of self-evaluation), the bed's surface
SELFEVAL_REPORT_FILE = "self_eval_report.json"  # what a self-evaluation did (oneshot self-eval)
RFT_CALIBRATION_FILE = "rft_calibration.json"  # the robot's own RFT fit for this cell (rft.calibration); optional
TRACKING_DIR = "tracking"
QTABLES_DIR = "qtables"
SELFEVAL_DIR = "selfeval"  # a self-evaluated policy's trial dataset (selfeval/rollouts) and plots
COACH_DIR = "coach"  # a coached policy's trial dataset (coach/rollouts) and plots
COACH_REPORT_FILE = "coach_report.json"  # what the last coaching did (oneshot coach)
COACH_ANSWERS_FILE = "coach_answers.json"  # every coached goal's answer (goal-conditioned: eval --goal-g interpolates)
CONFIG_FILE = "config.json"  # huggingface_hub.constants.CONFIG_NAME
WEIGHTS_FILE = "model.safetensors"  # huggingface_hub.constants.SAFETENSORS_SINGLE_FILE
PREPROCESSOR_NAME = "policy_preprocessor"  # lerobot.utils.constants.POLICY_PREPROCESSOR_DEFAULT_NAME
POSTPROCESSOR_NAME = "policy_postprocessor"  # lerobot.utils.constants.POLICY_POSTPROCESSOR_DEFAULT_NAME

RUNTIME_FILES = (SKILL_SEQUENCE_FILE, OBJECTS_FILE, CAMERA_FILE, TRACKED_POSES_FILE)  # required: the runtime reads them
OPTIONAL_FILES = (CLASSIFIER_FILE, CLASSIFIER_TEXT_FILE, LEARN_REPORT_FILE, TIMELINE_FILE, DEMO_GOAL_FILE,
                  SELFEVAL_REPORT_FILE, RFT_CALIBRATION_FILE, COACH_REPORT_FILE, COACH_ANSWERS_FILE)
SKILL_FOLDERS = (TRACKING_DIR, QTABLES_DIR, SELFEVAL_DIR, COACH_DIR)
LEROBOT_FILES = (CONFIG_FILE, WEIGHTS_FILE)
PROCESSOR_PREFIXES = (PREPROCESSOR_NAME, POSTPROCESSOR_NAME)

# ---------------------------------------------------------------------- versions
FORMAT_VERSION = 1  # of the policy folder (config fields + skill files); another version is refused on load
QTABLE_FORMAT = "oneshot-lerobot q-table v1"
# SKILL_SEQUENCE_FORMAT (the skill sequence's format string) is skills.spec's, re-exported here

# ---------------------------------------------------------------------- contents
POSE_WIDTH = 7  # x y z qx qy qz qw
TOOL_KEY = "tool"  # tracked_poses.npz: the tool's trajectory (frames, 7), world frame, NaN where lost
OBJECT_PREFIX = "object_"  # tracked_poses.npz: object_<id> (frames, 7) for each reference object
QTABLE_KEY = "q"
RELEARN = "re-run `oneshot learn --dataset DATASET --out FOLDER` to write a complete policy folder"
_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")
_QTABLE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_BOUND_TOLERANCE = 1e-9  # units of the parameter: bounds equal within rounding are equal


class PolicyFolderError(OneShotError, ValueError):
    """A policy folder that cannot be loaded or saved: incomplete, from another version, or not a folder."""


class QTableMismatchError(PolicyFolderError):
    """A Q-table artefact that does not fit the policy: another skill, a parameter that is not tunable, or state and
    action definitions (dims, units, bounds) the policy's skill does not have."""


class QTableIntegrityError(PolicyFolderError):
    """A Q-table artefact whose table or metadata changed after it was written (its content hash disagrees)."""


# ---------------------------------------------------------------------- finding and checking a folder
def resolve_policy_folder(path_or_repo_id: str | Path, *, revision: str | None = None,
                          cache_dir: str | Path | None = None, force_download: bool = False,
                          token: str | bool | None = None, local_files_only: bool = False) -> Path:
    """A local policy folder, or a hub repo id downloaded whole (`snapshot_download`: the skill files too).

    Whether the hub is reachable is the caller's (the CLI's) decision through `HF_HUB_OFFLINE`; nothing is forced."""
    text = str(path_or_repo_id)
    path = Path(text).expanduser()
    if path.exists():
        if not path.is_dir():
            raise PolicyFolderError(f"{path} is not a folder: pass the policy folder `oneshot learn` wrote "
                                    f"(it holds {SKILL_SEQUENCE_FILE}, {CONFIG_FILE}, ...)")
        return path
    if not _REPO_ID.match(text) or text.startswith((".", "/", "~")):
        raise PolicyFolderError(f"{path}: no such policy folder (and not a hub repo id): {RELEARN}")
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import HfHubHTTPError, LocalEntryNotFoundError
    from huggingface_hub.utils import HFValidationError

    try:
        local = snapshot_download(text, revision=revision, cache_dir=cache_dir, force_download=force_download,
                                  token=token, local_files_only=local_files_only)
    except (HfHubHTTPError, LocalEntryNotFoundError, HFValidationError, OSError) as exc:
        raise PolicyFolderError(f"{text}: no such local policy folder, and the hub repo could not be downloaded "
                                f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                                "check the path or repo id (offline: HF_HUB_OFFLINE=1 uses only the cache)") from None
    return Path(local)


def missing_files(folder: Path, names: tuple[str, ...] | list[str]) -> list[str]:
    """Those of `names` that are not files in `folder`."""
    return [name for name in names if not (Path(folder) / name).is_file()]


def check_format_version(folder: Path, version: Any) -> None:
    """Refuse a folder of another layout version (its config.json's `format_version`)."""
    if version != FORMAT_VERSION:
        raise PolicyFolderError(f"{Path(folder) / CONFIG_FILE}: format_version {version!r}, this oneshot-lerobot reads "
                                f"{FORMAT_VERSION}: {RELEARN}, or use the oneshot-lerobot version that wrote it")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise PolicyFolderError(f"{path}: missing: {RELEARN}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyFolderError(f"{path}: not JSON ({exc}): {RELEARN}") from None


def read_policy_config(folder: Path) -> dict:
    """config.json as JSON (no LeRobot needed), checked to be a one-shot policy's of this format version."""
    path = Path(folder) / CONFIG_FILE
    config = _read_json(path)
    if not isinstance(config, dict) or config.get("type") != POLICY_TYPE:
        found = config.get("type") if isinstance(config, dict) else type(config).__name__
        raise PolicyFolderError(f"{path}: policy type {found!r}, not {POLICY_TYPE!r}: this is not a one-shot "
                                "policy folder")
    check_format_version(folder, config.get("format_version"))
    return config


def policy_mode(folder: Path) -> str:
    """The mode the folder's config runs in (`skills` or `replay`; `skills` where the folder has no config.json)."""
    if not (Path(folder) / CONFIG_FILE).is_file():
        return POLICY_MODES[0]
    mode = str(read_policy_config(folder).get("mode", POLICY_MODES[0]))
    if mode not in POLICY_MODES:
        raise PolicyFolderError(f"{Path(folder) / CONFIG_FILE}: mode {mode!r} is not one of {', '.join(POLICY_MODES)}")
    return mode


def read_skill_sequence_json(folder: Path) -> dict:
    """skill_sequence.json as written, checked: JSON, this format, not empty, every entry a valid skill spec."""
    path = Path(folder) / SKILL_SEQUENCE_FILE
    sequence = _read_json(path)
    if not isinstance(sequence, dict) or sequence.get("format") != SKILL_SEQUENCE_FORMAT:
        found = sequence.get("format") if isinstance(sequence, dict) else type(sequence).__name__
        raise PolicyFolderError(f"{path}: format {found!r} is not {SKILL_SEQUENCE_FORMAT!r} "
                                f"(another version of oneshot-lerobot wrote it): {RELEARN}")
    if not sequence.get("skills"):
        raise PolicyFolderError(f"{path}: the skill sequence is empty: {RELEARN}")
    try:
        SkillSequence.from_json(sequence)
    except SkillSpecError as exc:
        raise PolicyFolderError(f"{path}: {exc}: {RELEARN}") from None
    return sequence


def read_skill_sequence(folder: Path) -> SkillSequence:
    """The folder's skill sequence, typed (`SkillSequence` of `SkillSpec`s)."""
    return SkillSequence.from_json(read_skill_sequence_json(folder))


def skill_names(folder: Path) -> list[str]:
    """The skill classes of the folder's sequence, in order."""
    return read_skill_sequence(folder).names


def write_skill_sequence(folder: Path, sequence: SkillSequence) -> Path:
    """skill_sequence.json (indented JSON, human-readable)."""
    path = Path(folder) / SKILL_SEQUENCE_FILE
    path.write_text(json.dumps(sequence.to_json(), indent=1))
    return path


def write_demo_goal(folder: Path, goal: dict) -> Path:
    """demo_goal.json: the demonstrated quantity as the robot perceived it (`carried`: grains, mass_kg, how) and
    the bed's surface height over the source container's floor (`bed_surface_m`)."""
    path = Path(folder) / DEMO_GOAL_FILE
    path.write_text(json.dumps(goal, indent=1, allow_nan=False))
    return path


def read_demo_goal(folder: Path) -> dict | None:
    """demo_goal.json, or None for a folder learned before it existed."""
    path = Path(folder) / DEMO_GOAL_FILE
    if not path.is_file():
        return None
    goal = _read_json(path)
    if not isinstance(goal, dict):
        raise PolicyFolderError(f"{path}: expected a JSON object (the demonstrated goal), got {type(goal).__name__}")
    return goal


def read_camera(folder: Path) -> dict:
    """camera.json: the demonstration camera's model (`perception.camera.CameraModel.to_dict`)."""
    path = Path(folder) / CAMERA_FILE
    camera = _read_json(path)
    if not isinstance(camera, dict):
        raise PolicyFolderError(f"{path}: expected a JSON object (the camera model), got {type(camera).__name__}")
    return camera


def write_camera(folder: Path, camera: dict) -> Path:
    path = Path(folder) / CAMERA_FILE
    path.write_text(json.dumps(camera, indent=1))
    return path


def read_tracked_poses(folder: Path) -> dict[str, np.ndarray]:
    """tracked_poses.npz: `tool` and `object_<id>` trajectories (frames, 7) x y z qx qy qz qw, plus the features."""
    path = Path(folder) / TRACKED_POSES_FILE
    try:
        with np.load(path, allow_pickle=False) as z:
            tracked = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise PolicyFolderError(f"{path}: missing: {RELEARN}") from None
    except (OSError, ValueError) as exc:
        raise PolicyFolderError(f"{path}: unreadable ({type(exc).__name__}: {exc}): {RELEARN}") from None
    if TOOL_KEY not in tracked:
        raise PolicyFolderError(f"{path}: no '{TOOL_KEY}' trajectory: {RELEARN}")
    return tracked


def tracked_objects(tracked: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """object id -> its demonstrated trajectory, from `read_tracked_poses`' mapping."""
    return {k[len(OBJECT_PREFIX):]: v for k, v in tracked.items() if k.startswith(OBJECT_PREFIX)}


def write_tracked_poses(folder: Path, tool: np.ndarray, objects: dict[str, np.ndarray], **arrays: Any) -> Path:
    """tracked_poses.npz (compressed): the tool's and each object's trajectory, plus any named arrays (psi, phi, fps)."""
    path = Path(folder) / TRACKED_POSES_FILE
    np.savez_compressed(path, **{TOOL_KEY: tool}, **{f"{OBJECT_PREFIX}{k}": v for k, v in objects.items()}, **arrays)
    return path


def demo_tool_poses(folder: Path | None) -> np.ndarray:
    """The demonstrated tool trajectory (frames, 7) float32, as `model.safetensors` carries it; (0, 7) for no folder."""
    if folder is None:
        return np.zeros((0, POSE_WIDTH), dtype=np.float32)
    path = Path(folder) / TRACKED_POSES_FILE
    try:
        with np.load(path, allow_pickle=False) as z:
            tool = np.asarray(z[TOOL_KEY], dtype=np.float32)
    except (OSError, KeyError, ValueError) as exc:
        raise PolicyFolderError(f"{path}: no readable '{TOOL_KEY}' trajectory ({exc}): {RELEARN}") from None
    if tool.ndim != 2 or tool.shape[1] != POSE_WIDTH:
        raise PolicyFolderError(f"{path}: '{TOOL_KEY}' has shape {tool.shape}, expected (frames, {POSE_WIDTH}): "
                                f"{RELEARN}")
    return tool


@dataclass(frozen=True)
class RuntimeFiles:
    """What the skill runtime reads from a folder: the sequence as written, the object database's path, the camera
    model and the demonstrated trajectories."""

    sequence: dict
    objects_yaml: Path
    camera: dict
    tracked: dict[str, np.ndarray]
    bed_surface_m: float | None = None  # the demonstration's bed surface over the source's floor (demo_goal.json)


def read_runtime_files(folder: Path) -> RuntimeFiles:
    """The runtime's inputs, or PolicyFolderError naming the file (the sequence's format is the runtime's check)."""
    folder = Path(folder)
    missing = missing_files(folder, RUNTIME_FILES)
    if missing:
        raise PolicyFolderError(f"{folder}: policy folder lacks {', '.join(missing)}: {RELEARN}")
    sequence = _read_json(folder / SKILL_SEQUENCE_FILE)
    if not isinstance(sequence, dict):
        raise PolicyFolderError(f"{folder / SKILL_SEQUENCE_FILE}: expected a JSON object: {RELEARN}")
    goal = read_demo_goal(folder) or {}
    surface = goal.get("bed_surface_m")
    return RuntimeFiles(sequence, folder / OBJECTS_FILE, read_camera(folder), read_tracked_poses(folder),
                        float(surface) if surface is not None else None)


def check_policy_folder(folder: Path, *, lerobot_files: bool = True) -> dict:
    """Refuse a folder the runtime cannot run; return its skill sequence (the JSON as written). `lerobot_files`:
    also config.json (a one-shot config of this format version) and the weights. Q-tables under qtables/ must
    load, keep their hash, and fit the sequence's skills."""
    folder = Path(folder)
    if not folder.is_dir():
        raise PolicyFolderError(f"{folder} is not a folder: pass the policy folder `oneshot learn` wrote")
    missing = missing_files(folder, list(RUNTIME_FILES) + (list(LEROBOT_FILES) if lerobot_files else []))
    if missing:
        raise PolicyFolderError(f"{folder}: policy folder lacks {', '.join(missing)}: {RELEARN}")
    if lerobot_files:
        read_policy_config(folder)
    sequence = read_skill_sequence_json(folder)
    load_qtables(folder, SkillSequence.from_json(sequence))
    return sequence


def folder_entries(folder: Path) -> list[str]:
    """The names under `folder` a policy folder carries besides config.json and the weights (skill files, their
    folders, processor files): what `save_pretrained` copies to a new place."""
    folder = Path(folder)
    names = [n for n in (*RUNTIME_FILES, *OPTIONAL_FILES) if (folder / n).is_file()]
    names += [n for n in SKILL_FOLDERS if (folder / n).is_dir()]
    names += sorted(p.name for p in folder.iterdir() if p.is_file() and p.name.startswith(PROCESSOR_PREFIXES))
    return list(dict.fromkeys(names))


def copy_policy_files(source: Path, destination: Path) -> None:
    """Copy `folder_entries(source)` into `destination` (folders replaced whole); a no-op onto itself."""
    source, destination = Path(source), Path(destination)
    if source.resolve() == destination.resolve():
        return
    for name in folder_entries(source):
        src, dst = source / name, destination / name
        if src.is_dir():
            shutil.rmtree(dst, ignore_errors=True)
            shutil.copytree(src, dst)
        else:
            shutil.copy2(src, dst)


def has_preprocessor(folder: Path) -> bool:
    return (Path(folder) / f"{PREPROCESSOR_NAME}.json").is_file()


# ---------------------------------------------------------------------- the Q-table artefact
def _canonical_json(value: Any) -> bytes:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


@dataclass(frozen=True)
class QTableVariable:
    """One axis of a Q-table: a state or action variable with its unit and bounds, and either the discrete values it
    takes (an action's choices, a state's levels) or a number of uniform bins over [lower, upper]."""

    name: str
    unit: str
    lower: float
    upper: float
    values: tuple[float, ...] | None = None
    bins: int | None = None

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise PolicyFolderError(f"a Q-table variable needs a name, got {self.name!r}")
        lower, upper = float(self.lower), float(self.upper)
        if not (math.isfinite(lower) and math.isfinite(upper) and lower <= upper):
            raise PolicyFolderError(f"Q-table variable {self.name!r}: bounds [{self.lower}, {self.upper}] are not "
                                    "finite and ordered")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        if (self.values is None) == (self.bins is None):
            raise PolicyFolderError(f"Q-table variable {self.name!r}: give either its discrete values or a number of "
                                    "bins (one axis of the table each)")
        if self.values is not None:
            values = tuple(float(v) for v in self.values)
            outside = [v for v in values if not lower - _BOUND_TOLERANCE <= v <= upper + _BOUND_TOLERANCE]
            if not values or outside or len(set(values)) != len(values):
                raise PolicyFolderError(f"Q-table variable {self.name!r}: values {list(values)} must be distinct and "
                                        f"within [{lower}, {upper}] {self.unit}")
            object.__setattr__(self, "values", values)
        elif int(self.bins) < 1:
            raise PolicyFolderError(f"Q-table variable {self.name!r}: bins={self.bins} (at least 1)")
        else:
            object.__setattr__(self, "bins", int(self.bins))

    @property
    def size(self) -> int:
        """The length of this variable's axis of the table."""
        return len(self.values) if self.values is not None else int(self.bins)

    def to_json(self) -> dict:
        d: dict[str, Any] = {"name": self.name, "unit": self.unit, "lower": self.lower, "upper": self.upper}
        if self.values is not None:
            d["values"] = list(self.values)
        else:
            d["bins"] = self.bins
        return d

    @classmethod
    def from_json(cls, d: Any) -> QTableVariable:
        if not isinstance(d, dict):
            raise PolicyFolderError(f"a Q-table variable must be an object, got {type(d).__name__}")
        try:
            values = d.get("values")
            return cls(str(d["name"]), str(d["unit"]), float(d["lower"]), float(d["upper"]),
                       values=None if values is None else tuple(values), bins=d.get("bins"))
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyFolderError(f"Q-table variable {d.get('name')!r}: missing or malformed field "
                                    f"({type(exc).__name__}: {exc})") from None


@dataclass(frozen=True)
class RolloutSource:
    """The rollout dataset whose episodes produced a table: a hub repo id and/or a local root, and the episodes."""

    repo_id: str | None
    root: str | None
    episodes: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.repo_id and not self.root:
            raise PolicyFolderError("a Q-table's rollout dataset needs a repo id or a root (where its episodes are)")
        object.__setattr__(self, "root", None if self.root is None else str(self.root))
        object.__setattr__(self, "episodes", tuple(int(e) for e in self.episodes))

    def to_json(self) -> dict:
        return {"repo_id": self.repo_id, "root": self.root, "episodes": list(self.episodes)}

    @classmethod
    def from_json(cls, d: Any) -> RolloutSource:
        if not isinstance(d, dict):
            raise PolicyFolderError(f"a Q-table's rollout_dataset must be an object, got {type(d).__name__}")
        return cls(d.get("repo_id"), d.get("root"), tuple(d.get("episodes") or ()))


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


@dataclass(frozen=True, eq=False)
class QTableArtefact:
    """A Q-table that tunes one parameter of one skill of a policy, with everything needed to trust and reuse it.

    `table` has shape (state sizes..., action sizes...). `skill_index` is the skill's position in the policy's
    sequence (a sequence may hold one skill class twice). `save(folder)` writes `qtables/<name>.npz` and
    `qtables/<name>.json` into the policy folder; `load(path)` reads either (or the name without a suffix) and
    verifies the content hash; `check_against(spec)` refuses a table that does not fit the policy's skill."""

    skill: str
    skill_index: int
    parameter: str
    states: tuple[QTableVariable, ...]
    actions: tuple[QTableVariable, ...]
    table: np.ndarray
    hyper_parameters: dict
    seed: int
    episodes: int
    rollout_dataset: RolloutSource
    name: str = ""
    created: str = field(default_factory=_now)
    tool_version: str = f"oneshot-lerobot {__version__}"

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", tuple(self.states))
        object.__setattr__(self, "actions", tuple(self.actions))
        if not self.actions:
            raise PolicyFolderError(f"Q-table for {self.skill}.{self.parameter}: no action variable")
        table = np.array(self.table, dtype=np.float64)
        expected = self.expected_shape
        if table.shape != expected:
            raise PolicyFolderError(f"Q-table for {self.skill}.{self.parameter}: table shape {table.shape} does not "
                                    f"match its state and action definitions {expected}")
        table.setflags(write=False)
        object.__setattr__(self, "table", table)
        name = self.name or f"{self.skill}-{self.skill_index}-{self.parameter}"
        if not _QTABLE_NAME.match(name) or name.endswith((".json", ".npz")):
            raise PolicyFolderError(f"Q-table name {name!r}: letters, digits, '_', '.', '-' only, no suffix")
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "skill_index", int(self.skill_index))
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "episodes", int(self.episodes))
        try:
            _canonical_json(self.hyper_parameters)
        except (TypeError, ValueError) as exc:
            raise PolicyFolderError(f"Q-table {name}: hyper-parameters must be plain finite JSON values ({exc})") from None

    @property
    def expected_shape(self) -> tuple[int, ...]:
        return tuple(v.size for v in self.states) + tuple(v.size for v in self.actions)

    # ------------------------------------------------------------------ metadata and hash
    def metadata(self) -> dict:
        """The JSON file's content without the content hash (what the hash covers, with the table)."""
        return {
            "format": QTABLE_FORMAT,
            "name": self.name,
            "skill": self.skill,
            "skill_index": self.skill_index,
            "parameter": self.parameter,
            "states": [v.to_json() for v in self.states],
            "actions": [v.to_json() for v in self.actions],
            "table": {"file": f"{self.name}.npz", "key": QTABLE_KEY, "shape": list(self.table.shape),
                      "dtype": "float64"},
            "hyper_parameters": self.hyper_parameters,
            "seed": self.seed,
            "episodes": self.episodes,
            "rollout_dataset": self.rollout_dataset.to_json(),
            "created": self.created,
            "tool_version": self.tool_version,
        }

    def content_hash(self) -> str:
        """sha256 of the canonical metadata JSON, a newline, and the table's little-endian float64 bytes."""
        digest = hashlib.sha256(_canonical_json(self.metadata()))
        digest.update(b"\n")
        digest.update(np.ascontiguousarray(self.table, dtype="<f8").tobytes())
        return f"sha256:{digest.hexdigest()}"

    # ------------------------------------------------------------------ files
    @staticmethod
    def paths(folder: Path, name: str) -> tuple[Path, Path]:
        """(table .npz, metadata .json) of the Q-table `name` in the policy folder `folder`."""
        base = Path(folder) / QTABLES_DIR
        return base / f"{name}.npz", base / f"{name}.json"

    def save(self, folder: Path, *, overwrite: bool = False) -> Path:
        """Write the table and its metadata under `folder`/qtables/; returns the JSON's path. Each file is written
        to a temporary name and renamed; the JSON last, so a crash leaves no JSON without its table."""
        table_path, meta_path = self.paths(folder, self.name)
        if meta_path.exists() and not overwrite:
            raise OutputExistsError(f"Q-table exists: {meta_path} (pass overwrite=True to replace it, or another name)")
        meta_path.parent.mkdir(parents=True, exist_ok=True)
        meta = {**self.metadata(), "content_hash": self.content_hash()}
        _write_atomically(table_path, lambda p: np.savez(p, **{QTABLE_KEY: self.table}))
        _write_atomically(meta_path, lambda p: p.write_text(json.dumps(meta, indent=1, allow_nan=False)))
        return meta_path

    @classmethod
    def load(cls, path: str | Path) -> QTableArtefact:
        """Read a Q-table (its .json, its .npz, or the path without suffix) and verify its content hash."""
        path = Path(path)
        stem = path.with_suffix("") if path.suffix in (".json", ".npz") else path
        meta_path, table_path = stem.with_name(stem.name + ".json"), stem.with_name(stem.name + ".npz")
        meta = _read_json(meta_path)
        if not isinstance(meta, dict) or meta.get("format") != QTABLE_FORMAT:
            found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
            raise PolicyFolderError(f"{meta_path}: format {found!r} is not {QTABLE_FORMAT!r}: not a Q-table of this "
                                    "oneshot-lerobot version")
        try:
            with np.load(table_path, allow_pickle=False) as z:
                table = z[QTABLE_KEY]
        except FileNotFoundError:
            raise PolicyFolderError(f"{meta_path}: its table {table_path.name} is missing") from None
        except (OSError, KeyError, ValueError) as exc:
            raise PolicyFolderError(f"{table_path}: unreadable Q-table ({type(exc).__name__}: {exc})") from None
        try:
            artefact = cls(
                skill=str(meta["skill"]), skill_index=int(meta["skill_index"]), parameter=str(meta["parameter"]),
                states=tuple(QTableVariable.from_json(v) for v in meta["states"]),
                actions=tuple(QTableVariable.from_json(v) for v in meta["actions"]),
                table=table, hyper_parameters=meta["hyper_parameters"], seed=int(meta["seed"]),
                episodes=int(meta["episodes"]), rollout_dataset=RolloutSource.from_json(meta["rollout_dataset"]),
                name=str(meta["name"]), created=str(meta["created"]), tool_version=str(meta["tool_version"]))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, PolicyFolderError):
                raise PolicyFolderError(f"{meta_path}: {exc}") from None
            raise PolicyFolderError(f"{meta_path}: missing or malformed field ({type(exc).__name__}: {exc})") from None
        stored, computed = meta.get("content_hash"), artefact.content_hash()
        if stored != computed:
            raise QTableIntegrityError(f"{meta_path}: content hash {str(stored)[:19]}... does not match its table and "
                                       f"metadata ({computed[:19]}...): the Q-table was changed after it was "
                                       "written; re-run the self-evaluation or coaching that produced it")
        return artefact

    # ------------------------------------------------------------------ fitting the policy
    def check_against(self, spec: SkillSpec) -> None:
        """Refuse (QTableMismatchError, one line) a table that does not fit `spec`, the policy's skill number
        `skill_index`: another skill class, a parameter the skill cannot tune, action variables in another unit or
        beyond the parameter's bounds, or dims that do not match the parameter's size (K waypoints: one action per
        decision with a `waypoint` state of K values, or K action dims; a scalar: one action dim)."""
        where = f"Q-table {self.name} (skill {self.skill_index} {self.skill!r}, parameter {self.parameter!r})"
        if spec.skill != self.skill:
            raise QTableMismatchError(f"{where}: the policy's skill {self.skill_index} is {spec.skill!r}, not "
                                      f"{self.skill!r}: this table belongs to another policy")
        try:
            tunable = spec.tunable(self.parameter)
        except SkillSpecError as exc:
            raise QTableMismatchError(f"{where}: {exc}") from None
        size = spec.tunable_size(self.parameter)
        for v in self.actions:
            if v.unit != tunable.unit:
                raise QTableMismatchError(f"{where}: action {v.name!r} is in {v.unit!r}, the parameter in "
                                          f"{tunable.unit!r}")
            if v.lower < tunable.lower - _BOUND_TOLERANCE or v.upper > tunable.upper + _BOUND_TOLERANCE:
                raise QTableMismatchError(f"{where}: action {v.name!r} bounds [{v.lower}, {v.upper}] {v.unit} exceed "
                                          f"the parameter's [{tunable.lower}, {tunable.upper}] {tunable.unit}")
        dims = len(self.actions)
        if dims not in (1, size):
            raise QTableMismatchError(f"{where}: {dims} action dims, the policy's parameter holds {size} value(s) "
                                      f"(1 action dim per decision, or {size})")
        if dims == size:
            return
        index = next((v for v in self.states if v.name == tunable.index_state), None)
        if index is None:
            raise QTableMismatchError(f"{where}: no {tunable.index_state!r} state: a one-dim action tunes one of the "
                                      f"{size} {tunable.index_state}s at a time, so the state must say which")
        if index.size != size:
            raise QTableMismatchError(f"{where}: state {index.name!r} has {index.size} values, the policy's "
                                      f"{self.skill} has {size} {tunable.index_state}s")

    def check_against_sequence(self, sequence: SkillSequence) -> None:
        """`check_against` the skill at `skill_index` of the policy's sequence (a missing one is a mismatch too)."""
        if not 0 <= self.skill_index < len(sequence):
            raise QTableMismatchError(f"Q-table {self.name}: tunes skill {self.skill_index} ({self.skill!r}), the "
                                      f"policy has {len(sequence)} skills ({', '.join(sequence.names)})")
        self.check_against(sequence.skills[self.skill_index])

    def with_table(self, table: np.ndarray, **changes: Any) -> QTableArtefact:
        """A copy with another table (and any other field changed), e.g. after more episodes."""
        return dataclasses.replace(self, table=table, **changes)


def _write_atomically(path: Path, write) -> None:
    """`write(tmp)` into a temporary file beside `path`, then rename it onto `path`."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def list_qtables(folder: Path) -> list[Path]:
    """The metadata files of the Q-tables in a policy folder (qtables/*.json), sorted by name."""
    base = Path(folder) / QTABLES_DIR
    return sorted(p for p in base.glob("*.json") if not p.name.startswith(".")) if base.is_dir() else []


def load_qtables(folder: Path, sequence: SkillSequence | None = None) -> list[QTableArtefact]:
    """Every Q-table of the folder, hash-verified, and checked against `sequence` (the folder's own if None)."""
    paths = list_qtables(folder)
    if not paths:
        return []
    sequence = read_skill_sequence(folder) if sequence is None else sequence
    tables = [QTableArtefact.load(p) for p in paths]
    for table in tables:
        table.check_against_sequence(sequence)
    return tables


__all__ = [
    # names and versions
    "CAMERA_FILE", "CLASSIFIER_FILE", "CLASSIFIER_TEXT_FILE", "COACH_ANSWERS_FILE", "COACH_DIR", "COACH_REPORT_FILE",
    "CONFIG_FILE", "FORMAT_VERSION", "LEARN_REPORT_FILE",
    "LEROBOT_FILES", "OBJECTS_FILE", "OPTIONAL_FILES", "POSTPROCESSOR_NAME", "PREPROCESSOR_NAME",
    "PROCESSOR_PREFIXES", "QTABLES_DIR", "QTABLE_FORMAT", "RELEARN", "RUNTIME_FILES", "SKILL_FOLDERS",
    "SKILL_SEQUENCE_FILE", "SKILL_SEQUENCE_FORMAT", "DEMO_GOAL_FILE", "RFT_CALIBRATION_FILE", "SELFEVAL_DIR",
    "SELFEVAL_REPORT_FILE", "TIMELINE_FILE", "TRACKED_POSES_FILE", "TRACKING_DIR", "WEIGHTS_FILE",
    # errors
    "PolicyFolderError", "QTableIntegrityError", "QTableMismatchError",
    # the folder
    "RuntimeFiles", "check_format_version", "check_policy_folder", "copy_policy_files", "demo_tool_poses",
    "folder_entries", "has_preprocessor", "missing_files", "policy_mode", "read_camera", "read_policy_config",
    "read_demo_goal", "read_runtime_files", "read_skill_sequence", "read_skill_sequence_json", "read_tracked_poses",
    "write_demo_goal",
    "resolve_policy_folder", "skill_names", "tracked_objects", "write_camera", "write_skill_sequence",
    "write_tracked_poses",
    # Q-tables
    "QTableArtefact", "QTableVariable", "RolloutSource", "list_qtables", "load_qtables",
]
