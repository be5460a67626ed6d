"""Sharing on a Hugging Face hub: `oneshot push` / `oneshot pull` of datasets and policy folders, with their cards,
versions and lineage, and `resolve_repo` for verbs that accept a repo id where a local folder is expected.

Why it is done this way:

- A dataset goes up through LeRobot's own `LeRobotDataset.push_to_hub`: it uploads the root (not `images/`; not the
  root's README.md either, the card for the local repo id: the card for this one follows) and tags
  the pushed revision with the codebase version (`v3.0`), the tag LeRobot looks for when it downloads a dataset. Its
  card is the project's (`write_dataset_card`: LeRobot's card plus the dataset's provenance, from
  `meta/conversion.json` or the rollout metadata), written for the repo id it goes to, in a scratch folder.
- A policy folder goes up as it is, every file in ONE commit (`create_commit`, what `upload_folder` does) with its
  model card beside the files: a pull gives back the folder bit for bit, and a push cut off halfway leaves no half
  version on the hub. Files the folder no longer has are deleted in that commit, so a branch mirrors the folder.
- A pull downloads into a hidden sibling of DIR and renames it (`outputs.atomic_output`): DIR is whole or absent.
- Versions: `--revision` pushes to a branch (made from main if new), `--tag` tags the commit just pushed (a tag that
  exists is refused before anything is uploaded: tags are not moved behind anyone's back).
- Tokens come from huggingface_hub's usual places (`HF_TOKEN`, `hf auth login`). No message here quotes one: they
  are built from the error's kind and status, and scrubbed of the token anyway.
- Cards are checked before anything is uploaded. huggingface_hub 0.35's `RepoCard.validate()` posts to
  https://huggingface.co whatever HF_ENDPOINT says, so it is used only when the endpoint is the official hub; against
  another endpoint the card's YAML metadata is checked here (and the endpoint's own `/api/validate-yaml`, which
  `create_commit` calls for a README.md, still has its say).
- Lineage (parent policy, demonstration, trial datasets) is named by repo id and commit where this machine knows
  them: a path inside the hub cache names its repo and commit; a folder that `oneshot push` / `oneshot pull` handled
  is remembered in `HF_HOME/oneshot-lerobot/hub_records.jsonl` for as long as its files are unchanged (names,
  sizes, modification times); otherwise the card gives the local path and says so.

huggingface_hub is imported inside the functions (cheap); LeRobot and torch only for a dataset push.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import tempfile
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import __version__
from .constants import (
    BC_META_FILE,
    COACH_META_FILE,
    CONVERSION_FILE,
    DATASET_CARD_FILE,
    EVAL_META_FILE,
    PARTIAL_INFIX,
    POLICY_TYPE,
    SELFEVAL_META_FILE,
)
from .errors import OneShotError, UsageError
from .outputs import atomic_output, refuse_existing

OFFICIAL_ENDPOINT = "https://huggingface.co"
REPO_TYPES = ("model", "dataset")
KIND_REPO_TYPE = {"policy": "model", "model": "model", "dataset": "dataset"}
INFO_FILE = "meta/info.json"
CONFIG_FILE = "config.json"
EVAL_INFO_FILE = "eval_info.json"
#: a policy folder's trial datasets, and the suffix of the repo `--with-datasets` pushes each one to
TRIAL_DATASETS = {"selfeval/rollouts": "selfeval-rollouts", "coach/rollouts": "coach-rollouts"}
DEMO_SUFFIX = "demo"  # --with-datasets: the demonstration dataset `learn` read, as NS/NAME-demo
SKIPPED_PARTS = (".cache", ".git")  # huggingface_hub's local_dir bookkeeping, a git checkout
HUB_KEPT_FILES = (".gitattributes",)  # what the hub puts into every repo: neither pushed nor deleted nor pulled
RECORDS_FILE = "oneshot-lerobot/hub_records.jsonl"  # under HF_HOME
_REPO_ID = re.compile(r"^(?P<id>[A-Za-z0-9][\w.-]*/[A-Za-z0-9][\w.-]*)(?:@(?P<rev>[\w./-]+))?$")
_CACHE_PATH = re.compile(r"(?P<type>models|datasets)--(?P<ns>[^/]+?)--(?P<name>[^/]+)/snapshots/(?P<sha>[0-9a-f]{40})")
_SHA_SHOWN = 12


class HubError(OneShotError, RuntimeError):
    """The hub refused or could not do what was asked (token, repo, revision, network, card): one line, exit 2."""


# ---------------------------------------------------------------------------------------------- names and kinds
def parse_repo_ref(text: str | os.PathLike) -> tuple[str, str | None] | None:
    """`NS/NAME` or `NS/NAME@REVISION` -> (repo id, revision or None); None for anything else."""
    match = _REPO_ID.match(str(text))
    if match is None or str(text).startswith((".", "/", "~")):
        return None
    return match["id"], match["rev"]


def is_repo_ref(text: str | os.PathLike | None) -> bool:
    """Whether `text` names a hub repo rather than a local folder (no such path here, and NS/NAME[@REV] in form)."""
    return bool(text) and not Path(str(text)).expanduser().exists() and parse_repo_ref(text) is not None


def artefact_kind(path: str | Path) -> str:
    """"dataset" (a LeRobot root: meta/info.json) or "policy" (config.json of type "oneshot"); HubError otherwise."""
    path = Path(path)
    if not path.is_dir():
        raise HubError(f"{path}: no such folder (push takes a LeRobot dataset root or a one-shot policy folder)")
    if (path / INFO_FILE).is_file():
        return "dataset"
    config = path / CONFIG_FILE
    if config.is_file():
        with contextlib.suppress(OSError, ValueError):
            if json.loads(config.read_text()).get("type") == POLICY_TYPE:
                return "policy"
        raise HubError(f"{config}: not a one-shot policy's config (type {POLICY_TYPE!r}): push takes a LeRobot dataset "
                       "root or a one-shot policy folder")
    raise HubError(f"{path} is neither a dataset (no {INFO_FILE}) nor a policy folder (no {CONFIG_FILE}): push takes "
                   "the folder `oneshot convert`, `oneshot eval`, `oneshot learn`, `self-eval` or `coach` wrote")


def endpoint() -> str:
    from huggingface_hub import constants

    return constants.ENDPOINT.rstrip("/")


def go_offline() -> None:
    """Set HF_HUB_OFFLINE=1 (unless the user set it) and tell the already imported client: huggingface_hub reads the
    variable once, at import, and the CLI fetches a repo argument online before an offline verb runs."""
    value = os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from huggingface_hub import constants
    from huggingface_hub.utils import reset_sessions

    constants.HF_HUB_OFFLINE = value.upper() in ("1", "ON", "YES", "TRUE")
    reset_sessions()


def _api(token: str | None):
    from huggingface_hub import HfApi

    return HfApi(token=token)


# ---------------------------------------------------------------------------------------------- errors, tokens
def _scrub(text: str, token: str | None) -> str:
    from huggingface_hub import get_token

    for secret in {token, get_token()} - {None, ""}:
        text = text.replace(secret, "***")
    return " ".join(text.split())


def _chain(exc: BaseException) -> Iterator[BaseException]:
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        yield exc
        exc = exc.__cause__ or exc.__context__


def _explain(exc: BaseException, repo: str, repo_type: str | None, revision: str | None,
             pushing: bool) -> str | None:
    """What went wrong, in words a user can act on; None for an error that is not the hub's (a bug: keep it)."""
    import requests
    from huggingface_hub import constants, get_token
    from huggingface_hub import errors as hf

    what = f"{repo_type} repo {repo}" if repo_type else f"repo {repo}"
    offline = constants.HF_HUB_OFFLINE
    if pushing and isinstance(exc, hf.OfflineModeIsEnabled):
        return "HF_HUB_OFFLINE=1 forbids talking to the hub: unset it (or set it to 0) to push"
    if isinstance(exc, hf.OfflineModeIsEnabled) or (offline and isinstance(exc, hf.LocalEntryNotFoundError)):
        return (f"{repo}{'@' + revision if revision else ''} is not in the hub cache and HF_HUB_OFFLINE=1 forbids "
                "downloading it: unset HF_HUB_OFFLINE (or set it to 0) and try again")
    if isinstance(exc, hf.RevisionNotFoundError):
        return f"{what} has no revision {revision or 'main'!r} (a branch, a tag or a commit sha): check --revision"
    if isinstance(exc, hf.RepositoryNotFoundError):
        return (f"no {what} on {endpoint()} that this token may read: check the id (and, for `oneshot pull`, "
                "--repo-type); a private repo needs a token (HF_TOKEN or `hf auth login`)")
    if isinstance(exc, hf.EntryNotFoundError):
        return f"a file of {what} is missing on the hub ({str(exc).splitlines()[0]})"
    if isinstance(exc, hf.HfHubHTTPError) and exc.response is not None:
        status = exc.response.status_code
        if status == 401:
            if not get_token():
                return (f"{endpoint()} wants a token for this (401) and none was found: set HF_TOKEN or log in with "
                        "`hf auth login`")
            return f"{endpoint()} refused the token (401): set HF_TOKEN to a valid token or log in again"
        if status == 403:
            return f"the token may not do this on {what} (403 forbidden): use a token with write access to it"
        server = (exc.server_message or "").strip().splitlines()
        return f"{endpoint()} answered {status} for {what}" + (f": {server[0]}" if server else "")
    for cause in _chain(exc):
        if isinstance(cause, (requests.ConnectionError, requests.Timeout, ConnectionError, TimeoutError)):
            return (f"the connection to {endpoint()} failed ({type(cause).__name__}): nothing local was changed; check "
                    "the network (or HF_ENDPOINT) and run the command again")
    if isinstance(exc, hf.LocalEntryNotFoundError):
        return f"{repo} could not be downloaded and is not in the hub cache: check the network (or HF_ENDPOINT)"
    if isinstance(exc, ValueError) and "Invalid metadata in README.md" in str(exc):
        return f"{endpoint()} refused the card's metadata ({str(exc).splitlines()[-1]})"
    return None


@contextlib.contextmanager
def hub_errors(action: str, repo: str, *, repo_type: str | None = None, revision: str | None = None,
               token: str | None = None, pushing: bool = False) -> Iterator[None]:
    """Turn what the hub and the network do wrong into one `HubError` line: "<action>: <what, what to do>"."""
    try:
        yield
    except OneShotError:
        raise
    except Exception as exc:
        reason = _explain(exc, repo, repo_type, revision, pushing)
        if reason is None:
            raise
        raise HubError(_scrub(f"{action}: {reason}", token)) from None


def _check_repo_id(repo_id: str) -> None:
    ref = parse_repo_ref(repo_id)
    if ref is None or ref[1] is not None:
        raise UsageError(f"--repo-id {repo_id!r}: a hub repo id is NAMESPACE/NAME (letters, digits, - _ .)")


# ---------------------------------------------------------------------------------------------- cards
def _card_metadata(text: str) -> dict:
    match = re.match(r"^---\n(.*?)\n---\n", text, flags=re.S)
    if match is None:
        raise HubError("the card has no YAML metadata block (--- ... ---) at its top")
    import yaml

    try:
        data = yaml.safe_load(match.group(1))
    except yaml.YAMLError as exc:
        raise HubError(f"the card's YAML metadata does not parse: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise HubError("the card's YAML metadata is not a mapping")
    return data


def check_card_locally(text: str) -> dict:
    """The checks of the hub's card validator that matter for these cards: the metadata parses as a mapping, the
    list fields are lists of strings, the string fields strings, each `configs` entry names its data files."""
    data = _card_metadata(text)
    for key in ("tags", "datasets", "task_categories"):
        value = data.get(key)
        if value is not None and not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise HubError(f"the card's metadata field {key!r} must be a list of strings, not {value!r}")
    for key in ("license", "library_name", "pipeline_tag"):
        if key in data and not isinstance(data[key], str):
            raise HubError(f"the card's metadata field {key!r} must be a string, not {data[key]!r}")
    base = data.get("base_model")
    if base is not None and not (isinstance(base, str) or (isinstance(base, list) and all(isinstance(b, str)
                                                                                          for b in base))):
        raise HubError(f"the card's metadata field 'base_model' must be a repo id or a list of them, not {base!r}")
    for config in data.get("configs") or []:
        if not (isinstance(config, dict) and config.get("config_name") and config.get("data_files")):
            raise HubError(f"the card's metadata 'configs' entry {config!r} needs config_name and data_files")
    return data


def validate_card(card: Any, repo_type: str) -> None:
    """The hub's own validation on the official hub (`RepoCard.validate` posts there whatever HF_ENDPOINT says);
    against any other endpoint, `check_card_locally`."""
    if endpoint() == OFFICIAL_ENDPOINT:
        with hub_errors("card validation", "the card", repo_type=repo_type):
            try:
                card.validate(repo_type=repo_type)
            except ValueError as exc:
                raise HubError(f"the hub refused the {repo_type} card: {' '.join(str(exc).split())}") from None
        return
    check_card_locally(str(card))


def _dataset_story(root: Path) -> tuple[str | None, list[str], tuple[str, ...]]:
    """(description, provenance lines, tags) of a dataset from its project meta files, as its writer put them."""
    from .dataset_io.reading import read_meta_json

    conversion = read_meta_json(root, CONVERSION_FILE, required=False)
    if conversion is not None:
        from .bags.provenance import card_lines

        task = (conversion.get("recipe") or {}).get("task")
        return (f"Task: {task}" if task else None), card_lines(conversion), ("rosbag",)
    eval_meta = read_meta_json(root, EVAL_META_FILE, required=False)
    if eval_meta is not None:
        from .evaluation.rollout_dataset import rollout_provenance

        n = len(eval_meta.get("episodes", []))
        return (f"Rollouts of a one-shot policy on the MuJoCo twin (`oneshot eval`): {n} episode(s), one per trial.",
                rollout_provenance(eval_meta), ("rollouts", "mujoco-twin"))
    for meta_file, verb, tag in ((SELFEVAL_META_FILE, "self-eval", "self-evaluation"),
                                 (COACH_META_FILE, "coach", "coaching")):
        meta = read_meta_json(root, meta_file, required=False)
        if meta is not None:
            settings = (f"bootstrap {meta.get('bootstrap')}" if verb == "self-eval" else
                        f"goal {1000 * float(meta.get('goal_kg') or 0):g} g, {json.dumps(meta.get('input'))}")
            return (f"{tag.capitalize()} trials of a one-shot policy on the MuJoCo twin (`oneshot {verb}`): "
                    f"{len(meta.get('trials') or [])} episode(s), one per trial.",
                    [f"policy: `{meta.get('policy')}`, {settings}, seed {meta.get('seed')}",
                     f"learner records in `{meta_file}`"], (tag, "mujoco-twin"))
    bc = read_meta_json(root, BC_META_FILE, required=False)
    if bc is not None:
        source = bc.get("source") or {}
        return ("One demonstration as a behaviour-cloning dataset (`oneshot learn --bc-dataset`).",
                [f"demonstration: `{source.get('dataset')}` episode {source.get('episode_index')}",
                 f"policy folder: `{bc.get('policy')}`; segments in `{BC_META_FILE}`"], ("behaviour-cloning",))
    return None, ["no provenance recorded (the dataset was not written by oneshot-lerobot)"], ()


def dataset_card_text(root: str | Path, repo_id: str, *, lines: Sequence[str] = ()) -> str:
    """The card of the dataset at `root` as `repo_id`: `write_dataset_card`'s (LeRobot's card: structure, license,
    tags; the provenance from the project's meta files, plus `lines`), made in a scratch folder so the dataset
    itself is not touched."""
    from .dataset_io.writing import write_dataset_card

    root = Path(root)
    description, provenance, tags = _dataset_story(root)
    provenance = [*provenance, *lines, f"pushed by oneshot-lerobot {__version__} (`oneshot push`)"]
    with tempfile.TemporaryDirectory(prefix="oneshot-card-") as scratch:
        (Path(scratch) / "meta").mkdir()
        shutil.copyfile(root / INFO_FILE, Path(scratch) / INFO_FILE)
        card = write_dataset_card(scratch, repo_id=repo_id, provenance=provenance, description=description,
                                  tags=tags)
        return card.read_text()


# ---------------------------------------------------------------------------------------------- where things are
@dataclass(frozen=True)
class Location:
    """Where an artefact is: a hub repo (and the commit, where known), or only a path on some machine."""

    path: str | None = None
    repo_type: str | None = None
    repo_id: str | None = None
    revision: str | None = None  # a commit sha where known, else the branch or tag it was given as

    def markdown(self) -> str:
        if self.repo_id is None:
            where = "a local folder" if self.path and Path(self.path).exists() else "where it was made, not here"
            return f"`{self.path}` ({where}; not known on the hub)"
        prefix = "/datasets" if self.repo_type == "dataset" else ""
        if self.revision:
            return f"[{self.repo_id}]({prefix}/{self.repo_id}/tree/{self.revision}) at `{self.revision[:_SHA_SHOWN]}`"
        return f"[{self.repo_id}]({prefix}/{self.repo_id})"


def _records_path() -> Path:
    from huggingface_hub import constants

    return Path(constants.HF_HOME) / RECORDS_FILE


def _artefact_files(folder: Path) -> dict[str, Path]:
    """relative posix path -> file, for every file of `folder` (links followed), without bookkeeping folders
    (SKIPPED_PARTS) or a staging folder of `atomic_output`."""
    out = {}
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder)
        if any(part in SKIPPED_PARTS or PARTIAL_INFIX in part for part in rel.parts) or not path.is_file():
            continue
        out[rel.as_posix()] = path
    return out


def _fingerprint(folder: Path) -> str:
    """Names, sizes and modification times of a folder's files: cheap, and changed by any edit of them."""
    digest = hashlib.sha256()
    for rel, path in _artefact_files(folder).items():
        stat = path.stat()
        digest.update(f"{rel}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode())
    return digest.hexdigest()


def remember(folder: str | Path, location: Location, action: str) -> None:
    """Note that `folder` is `location` (it was just pushed there or pulled from there), for later lineage: a
    convenience, so a record that cannot be written (a read-only HF_HOME) is skipped."""
    path = _records_path()
    folder = Path(folder).resolve()
    row = {"path": str(folder), "fingerprint": _fingerprint(folder), "repo_type": location.repo_type,
           "repo_id": location.repo_id, "revision": location.revision, "action": action, "time": time.time()}
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a") as f:
            f.write(json.dumps(row) + "\n")


def known_location(folder: str | Path) -> Location | None:
    """The hub location last recorded for `folder`, if its files are as they were then."""
    path, folder = _records_path(), Path(folder).resolve()
    if not path.is_file():
        return None
    rows = []
    for line in path.read_text().splitlines():
        with contextlib.suppress(ValueError):
            row = json.loads(line)
            if row.get("path") == str(folder):
                rows.append(row)
    if rows and rows[-1]["fingerprint"] == _fingerprint(folder):
        row = rows[-1]
        return Location(str(folder), row["repo_type"], row["repo_id"], row["revision"])
    return None


def locate(value: str | Path | None) -> Location | None:
    """Where the artefact a report names by `value` (a path, a hub cache path, a repo id) lives, as well as known."""
    if not value:
        return None
    text = str(value)
    cached = _CACHE_PATH.search(text)
    if cached:
        return Location(text, cached["type"][:-1], f"{cached['ns']}/{cached['name']}", cached["sha"])
    if Path(text).is_dir():
        return known_location(text) or Location(text)
    ref = parse_repo_ref(text)
    if ref is not None:
        return Location(None, None, ref[0], ref[1])
    return Location(text)


# ---------------------------------------------------------------------------------------------- the policy card
def _read(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def latest_eval(folder: Path, run: str | Path | None = None) -> tuple[Path, dict] | None:
    """The `oneshot eval` run whose figures go on the card: `run` (a run folder or its eval_info.json), else the
    newest run beside the policy folder whose eval_info.json names this folder; None when none is known."""
    if run is not None:
        path = Path(run) / EVAL_INFO_FILE if Path(run).is_dir() else Path(run)
        info = _read(path)
        if not isinstance(info, dict) or "aggregated" not in info:
            raise HubError(f"--eval {run}: no eval_info.json of an `oneshot eval` run there")
        return path, info
    found = []
    for path in folder.resolve().parent.glob(f"*/{EVAL_INFO_FILE}"):
        info = _read(path)
        policy = ((info or {}).get("oneshot") or {}).get("policy") if isinstance(info, dict) else None
        if policy and Path(policy).resolve() == folder.resolve():
            found.append((float(info["oneshot"].get("created_unix") or path.stat().st_mtime), path, info))
    return max(found, key=lambda t: t[0])[1:] if found else None


def _steps(folder: Path) -> list[dict]:
    """The self-evaluation and coaching runs whose reports the folder holds, oldest first (by their Q-table's
    creation), each {"kind", "file", "report", "qtable"}; the last one made this folder."""
    from .policies.oneshot import policy_folder as pf

    steps = []
    for kind, name in (("self-evaluation", pf.SELFEVAL_REPORT_FILE), ("coaching", pf.COACH_REPORT_FILE)):
        report = _read(folder / name)
        if isinstance(report, dict):
            table = _read(folder / pf.QTABLES_DIR / f"{report.get('qtable')}.json") or {}
            steps.append({"kind": kind, "file": name, "report": report, "qtable": table})
    return sorted(steps, key=lambda s: str(s["qtable"].get("created") or ""))


def _skill_lines(folder: Path) -> list[str]:
    from .policies.oneshot import policy_folder as pf

    sequence = pf.read_skill_sequence_json(folder)
    lines = [f"Task: {str(sequence.get('task')).rstrip('.')}. Learned from episode {sequence.get('episode_index')} of the "
             f"demonstration at {sequence.get('fps')} fps, poses from {sequence.get('pose_source')} "
             f"([{pf.SKILL_SEQUENCE_FILE}]({pf.SKILL_SEQUENCE_FILE})).", "",
             "| # | skill | reference object | goal state | demonstrated frames | tuned parameters |",
             "|---|---|---|---|---|---|"]
    for i, skill in enumerate(sequence["skills"]):
        goal = skill.get("goal_state") or {}
        seg = skill.get("segment") or {}
        frames = f"{seg.get('frame_start')}-{seg.get('frame_end')}" if seg else "-"
        tuned = ", ".join(f"`{k}` = {json.dumps(v)}" for k, v in (skill.get("tunables") or {}).items()) or "-"
        lines.append(f"| {i} | {skill.get('skill')}{' (transition)' if skill.get('transition') else ''} | "
                     f"{skill.get('reference_object')} | {goal.get('tool_state')}, contact {goal.get('contact')} | "
                     f"{frames} | {tuned} |")
    return lines


def _eval_lines(found: tuple[Path, dict] | None) -> list[str]:
    if found is None:
        return ["No `oneshot eval` run of this folder is known (push with `--eval RUN` to put one here)."]
    path, info = found
    agg, meta = info.get("aggregated") or {}, info.get("oneshot") or {}
    when = time.strftime("%Y-%m-%d", time.gmtime(float(meta["created_unix"]))) if meta.get("created_unix") else "?"
    lines = [f"From `{path.parent.name}/{EVAL_INFO_FILE}` ({meta.get('tool')}, {when}, mode `{meta.get('mode')}`): "
             f"{meta.get('suite_description') or (meta.get('suite') or {}).get('name')}.", "",
             "| metric | value |", "|---|---|"]
    names = {"pc_success": "success (%)", "n_episodes": "episodes", "n_success": "successes",
             "median_scooped_g": "median scooped (g)", "median_transferred_g": "median transferred (g)",
             "median_spilled_g": "median spilled (g)", "median_ft_delivered_g": "median delivered by F/T (g)",
             "median_effort_j": "median effort (J)", "median_duration_s": "median duration (s)",
             "n_skill_timeouts": "skill timeouts"}
    for key, label in names.items():
        if key in agg:
            value = agg[key]
            lines.append(f"| {label} | {round(value, 2) if isinstance(value, float) else value} |")
    if meta.get("success_definition"):
        lines += ["", f"Success: {meta['success_definition']}."]
    return lines


def _step_line(step: dict, parent: Location | None) -> str:
    r = step["report"]
    source = parent.markdown() if parent is not None else "?"
    if step["kind"] == "self-evaluation":
        if r.get("offline"):
            return f"- **self-evaluation** (`{step['file']}`), rebuilt offline from {r.get('trials')} stored trials"
        summary = r.get("summary") or {}
        return (f"- **self-evaluation** (`{step['file']}`) of {source}: {r.get('trials')} twin trials, bootstrap "
                f"{r.get('bootstrap')}, seed {r.get('seed')}, goal s* {1000 * float(r.get('goal_kg') or 0):.1f} g; "
                f"reached s* in {summary.get('first_reached', '?')} of the first and {summary.get('last_reached', '?')} "
                f"of the last trials; greedy scoop pitch offsets {[round(v, 3) for v in r.get('greedy_offsets') or []]}"
                f" rad, depth {1000 * float(r.get('greedy_depth_offset_m') or 0):+.0f} mm; Q-table `{r.get('qtable')}`")
    request = r.get("input") or {}
    delivered = r.get("greedy_delivered_g") or []
    return (f"- **coaching** (`{step['file']}`) of {source}: goal {request.get('goal_g')} g, {request.get('skill')} "
            f"along {request.get('axis')} {request.get('direction')}, {r.get('trials')} trials ({r.get('method')}); "
            f"greedy offset {r.get('greedy_value')} {r.get('unit', '')} delivering "
            f"{delivered[-1] if delivered else '?'} g; Q-table `{r.get('qtable')}`")


def policy_card_text(folder: str | Path, repo_id: str, *, trial_datasets: dict[str, Location] | None = None,
                     demo: Location | None = None, eval_run: str | Path | None = None) -> str:
    """The model card of a policy folder as `repo_id`: how to load it, its skill sequence, the latest evaluation,
    the self-evaluation and coaching runs with their Q-tables' hashes, and its lineage (parent policy, demonstration,
    trial datasets) by repo id and commit where known."""
    from huggingface_hub import ModelCardData

    from .policies.oneshot import policy_folder as pf

    folder, trial_datasets = Path(folder), trial_datasets or {}
    learn_report = _read(folder / pf.LEARN_REPORT_FILE) or {}
    steps = _steps(folder)
    parents = [locate(s["report"].get("policy")) for s in steps]
    demo = demo or locate(learn_report.get("dataset"))
    parent = parents[-1] if parents else None
    hub_datasets = [loc.repo_id for loc in (demo, *trial_datasets.values()) if loc and loc.repo_id]
    data = ModelCardData(license="apache-2.0", library_name="lerobot", pipeline_tag="robotics",
                         tags=["robotics", "lerobot", POLICY_TYPE, "oneshot-lerobot",
                               *[s["kind"] for s in steps]],
                         datasets=list(dict.fromkeys(hub_datasets)) or None,
                         base_model=parent.repo_id if parent and parent.repo_id and parent.repo_type != "dataset"
                         else None)
    made_by = {"self-evaluation": "tuned by self-evaluation, `oneshot self-eval`",
               "coaching": "coached, `oneshot coach`"}.get(steps[-1]["kind"] if steps else "", "`oneshot learn`")
    body = [f"# One-shot skill policy `{repo_id}`", "",
            f"A LeRobot policy of type `{POLICY_TYPE}` ({made_by}; oneshot-lerobot {__version__}): a sequence of "
            "skills learned from one demonstration of a contact-rich task, run by the skill runtime on the robot or "
            "its MuJoCo twin. The repo is the whole policy folder.", "",
            "```python", "from oneshot_lerobot.policies.oneshot import OneShotPolicy", "",
            f'policy = OneShotPolicy.from_pretrained("{repo_id}")', "```", "",
            f"or `oneshot pull {repo_id} --out DIR`, or `oneshot eval --policy {repo_id} --out RUN`.", "",
            "## Skill sequence", "", *_skill_lines(folder), "",
            "## Evaluation", "", *_eval_lines(latest_eval(folder, eval_run)), "",
            "## Self-evaluation and coaching", ""]
    if steps:
        body += [_step_line(step, loc) for step, loc in zip(steps, parents)]
    else:
        body.append("None: the skill sequence is as `oneshot learn` inferred it.")
    tables = sorted((folder / pf.QTABLES_DIR).glob("*.json"))
    if tables:
        body += ["", "Q-tables (content hash: sha256 over the metadata and the table, as `QTableArtefact` checks it "
                 "on load):", "", "| table | skill | parameter | trials | content hash | file sha256 |",
                 "|---|---|---|---|---|---|"]
        for path in tables:
            meta = _read(path) or {}
            npz = path.with_suffix(".npz")
            files = f"`{npz.name}` {_sha256(npz)}" if npz.is_file() else "-"
            body.append(f"| `{meta.get('name')}` | {meta.get('skill')} #{meta.get('skill_index')} | "
                        f"{meta.get('parameter')} | {meta.get('episodes')} | `{meta.get('content_hash')}` | {files} |")
    body += ["", "## Lineage", ""]
    body.append(f"- parent policy: {parent.markdown()}" if parent else "- parent policy: none (learned from the "
                "demonstration)")
    if demo is not None:
        body.append(f"- demonstration dataset: {demo.markdown()}, episode {learn_report.get('episode_index', '?')}")
    for sub in TRIAL_DATASETS:
        if (folder / sub).is_dir():
            pushed = trial_datasets.get(sub)
            body.append(f"- trial dataset `{sub}/` (in this repo)" + (f", also as {pushed.markdown()}" if pushed
                                                                         else ""))
    return f"---\n{data.to_yaml()}\n---\n\n" + "\n".join(body) + "\n"


# ---------------------------------------------------------------------------------------------- pushing
@dataclass
class PushResult:
    kind: str  # "dataset" | "policy"
    path: Path
    location: Location  # repo type, id and the commit pushed
    branch: str
    tag: str | None = None
    companions: list[PushResult] = field(default_factory=list)
    unchanged: bool = False  # the branch already held exactly these files: no new commit

    def lines(self) -> list[str]:
        loc = self.location
        prefix = "datasets/" if loc.repo_type == "dataset" else ""
        state = "already up to date at" if self.unchanged else "at commit"
        out = [f"pushed {self.kind} {self.path} -> {endpoint()}/{prefix}{loc.repo_id} ({loc.repo_type}), branch "
               f"{self.branch}, {state} {loc.revision}" + (f", tag {self.tag}" if self.tag else "")]
        for companion in self.companions:
            out += [f"  {line}" for line in companion.lines()]
        return out


def _check_tag_free(api, repo_id: str, repo_type: str, tag: str | None) -> None:
    from huggingface_hub.errors import RepositoryNotFoundError

    if not tag:
        return
    try:
        tags = {t.name: t.target_commit for t in api.list_repo_refs(repo_id, repo_type=repo_type).tags}
    except RepositoryNotFoundError:
        return
    if tag in tags:
        raise HubError(f"push: {repo_type} repo {repo_id} already has the tag {tag!r} (at {tags[tag][:_SHA_SHOWN]}): "
                       "tags are not moved; choose another --tag")


@contextlib.contextmanager
def _patched(owner: Any, name: str, value: Any) -> Iterator[None]:
    saved = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, saved)


def push_dataset(root: str | Path, repo_id: str, *, revision: str | None = None, tag: str | None = None,
                 private: bool = False, message: str | None = None, token: str | None = None,
                 lines: Sequence[str] = ()) -> PushResult:
    """Push the LeRobot v3.0 dataset at `root` to the dataset repo `repo_id` through `LeRobotDataset.push_to_hub`
    (files, then the card, then LeRobot's `v3.0` tag), on branch `revision` (default main); `tag` tags the result.

    LeRobot's push builds its own `HfApi()` and card; for the duration of the push they are this token's client
    (with the commit message) and the project's card, checked by `validate_card`."""
    from huggingface_hub import DatasetCard, HfApi
    from lerobot.datasets import lerobot_dataset

    from .dataset_io.reading import open_metadata

    root = Path(root)
    _check_repo_id(repo_id)
    open_metadata(root)  # a complete v3.0 dataset, or one line before anything goes up
    message = message or f"Upload dataset {root.name} (oneshot push)"
    text = dataset_card_text(root, repo_id, lines=lines)

    class PushApi(HfApi):
        def upload_folder(self, **kwargs):  # the folder's own README.md is the card for its local repo id: the
            kwargs.setdefault("commit_message", message)  # card for this one follows in the next commit
            kwargs["ignore_patterns"] = [*(kwargs.get("ignore_patterns") or []), DATASET_CARD_FILE]
            return super().upload_folder(**kwargs)

    api = PushApi(token=token)

    class Card(DatasetCard):
        def validate(self, repo_type: str | None = None) -> None:  # a plain card: the official check is its own
            validate_card(DatasetCard(str(self)), repo_type or "dataset")

        def push_to_hub(self, repo_id: str, repo_type: str | None = None, revision: str | None = None, **_):
            self.validate(repo_type)
            return api.upload_file(path_or_fileobj=str(self).encode(), path_in_repo=DATASET_CARD_FILE,
                                   repo_id=repo_id, repo_type=repo_type or "dataset", revision=revision,
                                   commit_message=f"{message}: dataset card")

    card = Card(text)
    card.validate("dataset")

    def no_download(*_, **__):
        raise HubError(f"{root}: LeRobot finds the dataset incomplete and would download it into the folder; "
                       "write the dataset again")

    with hub_errors(f"push {root} to {repo_id}", repo_id, repo_type="dataset", revision=revision, token=token,
                    pushing=True):
        _check_tag_free(api, repo_id, "dataset", tag)
        api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
        if revision:
            api.create_branch(repo_id, branch=revision, repo_type="dataset", exist_ok=True)
        before = api.repo_info(repo_id, repo_type="dataset", revision=revision).sha
        with _patched(lerobot_dataset.LeRobotDataset, "download", no_download):
            ds = lerobot_dataset.LeRobotDataset(repo_id, root=root)
        ds.revision = None  # push_to_hub branches from ds.revision ("v3.0"), which a new repo lacks: from main
        with _patched(lerobot_dataset, "HfApi", lambda *a, **k: api), \
                _patched(lerobot_dataset, "create_lerobot_dataset_card", lambda **kwargs: card):
            ds.push_to_hub(branch=revision, private=private)
        head = api.repo_info(repo_id, repo_type="dataset", revision=revision).sha
        if tag:
            api.create_tag(repo_id, tag=tag, revision=head, repo_type="dataset", tag_message=message)
    location = Location(str(root), "dataset", repo_id, head)
    remember(root, location, "push")
    return PushResult("dataset", root, location, revision or "main", tag, unchanged=head == before)


def push_policy(folder: str | Path, repo_id: str, *, revision: str | None = None, tag: str | None = None,
                private: bool = False, message: str | None = None, token: str | None = None,
                with_datasets: bool = False, eval_run: str | Path | None = None) -> PushResult:
    """Push a one-shot policy folder to the model repo `repo_id`: all its files and its model card in one commit on
    branch `revision` (default main), deleting files the folder no longer has; `tag` tags that commit.

    `with_datasets`: first push the datasets it came from as dataset repos of their own, linked from the card
    with their commits: its trial datasets (selfeval/rollouts -> NS/NAME-selfeval-rollouts, coach/rollouts ->
    NS/NAME-coach-rollouts) and the demonstration `learn` read (-> NS/NAME-demo) where it is a local dataset the
    hub does not know yet."""
    from huggingface_hub import CommitOperationAdd, CommitOperationDelete, ModelCard

    from .policies.oneshot import policy_folder as pf

    folder = Path(folder)
    _check_repo_id(repo_id)
    pf.check_policy_folder(folder)  # complete, this format, Q-tables intact: one line otherwise
    eval_found = latest_eval(folder, eval_run)  # a bad --eval is refused before anything goes up
    companions, trial_datasets, demo = [], {}, None
    if with_datasets:
        for sub, suffix in TRIAL_DATASETS.items():
            if (folder / sub / INFO_FILE).is_file():
                pushed = push_dataset(folder / sub, f"{repo_id}-{suffix}", revision=revision, tag=tag, private=private,
                                      message=message, token=token,
                                      lines=[f"the `{sub}` trial dataset of the policy `{repo_id}`"])
                companions.append(pushed)
                trial_datasets[sub] = pushed.location
        demo = locate((_read(folder / pf.LEARN_REPORT_FILE) or {}).get("dataset"))
        if demo is not None and demo.repo_id is None and demo.path and (Path(demo.path) / INFO_FILE).is_file():
            pushed = push_dataset(demo.path, f"{repo_id}-{DEMO_SUFFIX}", revision=revision, tag=tag, private=private,
                                  message=message, token=token,
                                  lines=[f"the demonstration the policy `{repo_id}` was learned from"])
            companions.append(pushed)
            demo = pushed.location
    text = policy_card_text(folder, repo_id, trial_datasets=trial_datasets, demo=demo,
                            eval_run=eval_found[0] if eval_found else None)
    validate_card(ModelCard(text), "model")
    files = {rel: path for rel, path in _artefact_files(folder).items()
             if rel != DATASET_CARD_FILE and rel not in HUB_KEPT_FILES}
    api = _api(token)
    branch = revision or "main"
    with hub_errors(f"push {folder} to {repo_id}", repo_id, repo_type="model", revision=revision, token=token,
                    pushing=True):
        _check_tag_free(api, repo_id, "model", tag)
        api.create_repo(repo_id, private=private, exist_ok=True)
        if revision:
            api.create_branch(repo_id, branch=revision, exist_ok=True)
        before = api.repo_info(repo_id, revision=branch).sha
        remote = set(api.list_repo_files(repo_id, revision=branch))
        operations = [CommitOperationAdd(rel, str(path)) for rel, path in files.items()]
        operations.append(CommitOperationAdd(DATASET_CARD_FILE, text.encode()))
        operations += [CommitOperationDelete(rel) for rel in sorted(remote - set(files) - {DATASET_CARD_FILE,
                                                                                           *HUB_KEPT_FILES})]
        with warnings.catch_warnings():  # its trial datasets' parquet files belong in the policy's repo
            warnings.filterwarnings("ignore", message="It seems that you are about to commit a data file")
            info = api.create_commit(repo_id, operations=operations, revision=branch,
                                     commit_message=message or f"Upload one-shot policy {folder.name} (oneshot push)")
        if tag:
            api.create_tag(repo_id, tag=tag, revision=info.oid, tag_message=message)
    location = Location(str(folder), "model", repo_id, info.oid)
    remember(folder, location, "push")
    return PushResult("policy", folder, location, branch, tag, companions, unchanged=info.oid == before)


def push(path: str | Path, repo_id: str, *, with_datasets: bool = False, eval_run: str | Path | None = None,
         **options: Any) -> PushResult:
    """`oneshot push`: a dataset root or a policy folder, whichever `path` is (`artefact_kind`)."""
    kind = artefact_kind(path)
    if kind == "dataset":
        if with_datasets or eval_run:
            raise UsageError("--with-datasets and --eval are for a policy folder; this is a dataset")
        return push_dataset(path, repo_id, **options)
    return push_policy(path, repo_id, with_datasets=with_datasets, eval_run=eval_run, **options)


# ---------------------------------------------------------------------------------------------- pulling
@dataclass
class PullResult:
    out: Path
    location: Location
    files: int

    def lines(self) -> list[str]:
        loc = self.location
        kind = "a one-shot policy folder" if (self.out / CONFIG_FILE).is_file() and loc.repo_type == "model" else (
            "a LeRobot dataset" if (self.out / INFO_FILE).is_file() else "files")
        return [f"pulled {loc.repo_type} repo {loc.repo_id} at commit {loc.revision} into {self.out}: {self.files} "
                f"file(s), {kind}"]


def _repo_type(api, repo_id: str, revision: str | None, wanted: str) -> str:
    """`wanted` unless "auto": then the one of model / dataset that exists (refused when both or neither do)."""
    from huggingface_hub import constants
    from huggingface_hub.errors import LocalEntryNotFoundError, RepositoryNotFoundError, RevisionNotFoundError

    if wanted != "auto":
        return wanted
    found = []
    for repo_type in REPO_TYPES:
        try:
            if constants.HF_HUB_OFFLINE:
                _cached_snapshot(repo_id, repo_type, revision)
            else:
                api.repo_info(repo_id, repo_type=repo_type, revision=revision)
        except RevisionNotFoundError:
            pass  # the repo exists: the download says what is wrong with the revision
        except (RepositoryNotFoundError, LocalEntryNotFoundError):  # the latter: offline, and not in the cache
            continue
        found.append(repo_type)
    if len(found) == 2:
        raise HubError(f"pull: both a model and a dataset repo are named {repo_id}: pass --repo-type model or dataset")
    if not found:
        if constants.HF_HUB_OFFLINE:
            return "model"  # the download then says that it is not cached
        raise RepositoryNotFoundError(f"no model or dataset repo {repo_id}")
    return found[0]


def _cached_snapshot(repo_id: str, repo_type: str, revision: str | None) -> Path:
    from huggingface_hub import snapshot_download

    return Path(snapshot_download(repo_id, repo_type=repo_type, revision=revision, local_files_only=True))


def pull(repo: str, out: str | Path, *, revision: str | None = None, repo_type: str = "auto",
         overwrite: bool = False, token: str | None = None) -> PullResult:
    """`oneshot pull`: the repo `repo` (NS/NAME, or NS/NAME@REVISION) at `revision` (default main) into the new
    folder `out`, downloaded beside it and renamed when complete. Offline (HF_HUB_OFFLINE=1) it is copied from the
    hub cache if the cache holds that version."""
    from huggingface_hub import constants, snapshot_download

    ref = parse_repo_ref(repo)
    if ref is None:
        raise UsageError(f"{repo!r}: a hub repo id is NAMESPACE/NAME (or NAMESPACE/NAME@REVISION)")
    repo_id, revision = ref[0], revision or ref[1]
    if repo_type not in ("auto", *REPO_TYPES):
        raise UsageError(f"--repo-type {repo_type}: one of auto, {', '.join(REPO_TYPES)}")
    out = Path(out)
    refuse_existing(out, overwrite=overwrite, what="pull destination")
    api = _api(token)
    with hub_errors(f"pull {repo_id}", repo_id, repo_type=None if repo_type == "auto" else repo_type,
                    revision=revision, token=token):
        kind = _repo_type(api, repo_id, revision, repo_type)
    with hub_errors(f"pull {repo_id}", repo_id, repo_type=kind, revision=revision, token=token):
        with atomic_output(out, overwrite=overwrite, what="pull destination") as staged:
            if constants.HF_HUB_OFFLINE:
                cached = _cached_snapshot(repo_id, kind, revision)
                shutil.copytree(cached, staged, ignore=shutil.ignore_patterns(*HUB_KEPT_FILES))  # links followed
                commit = cached.name
            else:
                commit = api.repo_info(repo_id, repo_type=kind, revision=revision).sha  # one version throughout
                staged.mkdir()
                snapshot_download(repo_id, repo_type=kind, revision=commit, local_dir=staged, token=token,
                                  ignore_patterns=list(HUB_KEPT_FILES))
                shutil.rmtree(staged / ".cache", ignore_errors=True)  # huggingface_hub's local_dir bookkeeping
    location = Location(str(out), kind, repo_id, commit)
    remember(out, location, "pull")
    return PullResult(out, location, len(_artefact_files(out)))


def resolve_repo(path_or_id: str | Path, kind: str, *, revision: str | None = None,
                 token: str | None = None) -> Path:
    """A local path as it is, or a hub repo (`NS/NAME`, `NS/NAME@REVISION`) downloaded into the hub cache (what
    the cache holds is not downloaded again) and its snapshot folder: for verbs that read a `kind` ("policy",
    "dataset") folder and may as well be given a repo id. Offline, only the cache is looked at."""
    from huggingface_hub import snapshot_download

    if kind not in KIND_REPO_TYPE:
        raise ValueError(f"resolve_repo: kind {kind!r} is not one of {', '.join(KIND_REPO_TYPE)}")
    text = str(path_or_id)
    path = Path(text).expanduser()
    if path.exists():
        return path
    ref = parse_repo_ref(text)
    if ref is None:
        raise HubError(f"{text}: no such {kind} folder, and not a hub repo id (NAMESPACE/NAME[@REVISION])")
    repo_id, revision = ref[0], revision or ref[1]
    repo_type = KIND_REPO_TYPE[kind]
    with hub_errors(f"{text}: no such local {kind} folder, and fetching the hub repo failed", repo_id,
                    repo_type=repo_type, revision=revision, token=token):
        return Path(snapshot_download(repo_id, repo_type=repo_type, revision=revision, token=token))
