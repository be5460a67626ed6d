"""rosbag(s) -> one LeRobot v3.0 dataset: orchestration, provenance, atomic output.

Bags are jobs of the one runner (`parallel.run_jobs`: this process, worker processes, or Ray). First every bag is
checked (it opens, has the required topics and known types, its streams' clocks agree; `checks.py`), all before any
heavy work starts; then each is converted in a single pass by `episode_writer.BagToDataset` into a one-bag dataset
(`jobs.py`), and the parts are merged with LeRobot's `aggregate_datasets`. Everything is written into a hidden
temporary folder beside `--out` (`outputs.atomic_output`) and renamed into place at the very end, so a failure or
Ctrl-C leaves nothing half-written where the dataset should be.

Many bags (`batch.py`): `skip_failed` converts what converts and reports the rest; `resume` (`resume.py`) appends
the bags a dataset does not hold yet; `dry_run_bags` makes the checks and the alignment pass, writing nothing.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._util import NullProgress, json_default
from ..constants import CONVERSION_FILE, RECIPE_COPY_FILE
from ..errors import UsageError
from ..outputs import atomic_output, refuse_existing
from ..parallel import JobFailed, RunnerConfig, run_jobs
from .batch import ALREADY_PRESENT, CHECKED, CONVERTED, FAILED, SKIPPED, BagStatus, BatchFailed
from .checks import BagCheck, bag_size, probe_clocks, require_some_stream, sha256_of, with_vocabularies
from .clocks import BagClock
from .episode_writer import ConversionError
from .jobs import BagJob, BagResult, CheckJob, check_bag_job, convert_bag_job, describe_job, worker_init
from .provenance import ConversionSummary, card_lines, skew_stats
from .recipe import Recipe
from .resume import ExistingDataset, load_existing, refuse_older_depth_format, save_stats_state

__all__ = ["ConversionError", "ConversionSummary", "DryRun", "convert_bags", "dry_run_bags", "probe_clocks",
           "sha256_of", "write_bag_dataset"]

DEFAULT_VCODEC = "libsvtav1"
PARTS_DIR = "parts"  # inside the staging folder: the one-bag datasets, removed with it


# ------------------------------------------------------------------------------------------------ one bag
def write_bag_dataset(
    bag: Path,
    recipe: Recipe,
    root: Path,
    repo_id: str,
    *,
    vcodec: str = DEFAULT_VCODEC,
    progress_position: int | None = 0,
    quiet: bool = False,
    clock: BagClock | None = None,
    sha256: str | None = None,
) -> dict[str, Any]:
    """Convert one bag into a fresh LeRobot dataset at `root` (which must not exist). Returns its provenance
    (`sha256`: the bag's hash when known already; otherwise it is hashed while it converts)."""
    from concurrent.futures import ThreadPoolExecutor

    from ..dataset_io.writing import write_image_stats
    from .depth import write_depth_stats
    from .episode_writer import BagToDataset

    t0 = time.perf_counter()
    hasher = ThreadPoolExecutor(max_workers=1)  # hashing the bag overlaps the conversion (hashlib frees the GIL)
    digest = hasher.submit(sha256_of, bag) if sha256 is None else None
    bar = _bar(bag.name, progress_position, quiet)
    try:
        writer = BagToDataset(bag, recipe, root, repo_id, vcodec=vcodec, progress=bar, clock=clock)
        writer.run()
        write_depth_stats(root, writer.histograms)
        write_image_stats(root, writer.image_stats)
        sha = digest.result() if digest is not None else sha256
    finally:
        bar.close()
        hasher.shutdown(wait=True)
    series = writer.series
    offset = writer.clock.offset_ns
    return {
        "bag": bag.name,
        "path": str(bag.resolve()),
        "sha256": sha,
        "size_bytes": bag_size(bag),
        "topics": writer.topics_in_bag,
        "clock": writer.clock.to_dict(),
        "episodes": writer.episodes,
        "skew": {s.key: skew_stats(s.skews_ns, offset) for s in series},
        "stamp_source": {s.key: s.stamp for s in series},
        "cameras": writer.intrinsics,
        "categories": {
            s.key: list(s.spec.categories or ())
            for s in series
            if s.spec is not None and s.spec.dtype == "category"
        },
        "missing_optional_topics": sorted(
            s.topic for s in recipe.streams if not s.required and s.topic not in writer.topics_in_bag
        ),
        "convert_seconds": round(time.perf_counter() - t0, 3),
        "_depth_histograms": writer.histograms,
        "_image_stats": writer.image_stats,
    }


def _bar(name: str, position: int | None, quiet: bool):
    """The bag's progress bar: frames written of the frames its span holds (set once the bag's index is read)."""
    if quiet:
        return NullProgress()
    from tqdm import tqdm

    return tqdm(
        desc=f"convert {name}", unit="frame", position=position, leave=position in (None, 0), mininterval=0.5
    )


def default_repo_id(out: Path) -> str:
    return f"local/{out.name}"


# ------------------------------------------------------------------------------------------------ checks
def _check_all(bags: list[Path], recipe: Recipe, runner: RunnerConfig, *, keep_going: bool, hash_bags: bool,
               quiet: bool, dry_run: bool = False, vcodec: str = DEFAULT_VCODEC) -> list[BagCheck]:
    """Every bag checked (and, for a dry run, aligned) on the runner; without `keep_going` the first bad bag stops
    the run (BatchFailed naming it, the other bags `skipped`)."""
    jobs = [CheckJob(str(b), recipe, hash_bag=hash_bags, keep_going=keep_going, dry_run=dry_run, vcodec=vcodec)
            for b in bags]
    try:
        return run_jobs(check_bag_job, jobs, runner, describe=describe_job,
                        progress=not quiet and len(jobs) > 1, desc="dry run" if dry_run else "check bags",
                        unit="bag")
    except JobFailed as exc:
        raise _stopped(exc, jobs, [BagStatus(str(b), SKIPPED) for b in bags]) from None


def _stopped(exc: JobFailed, jobs: Sequence[CheckJob | BagJob], statuses: list[BagStatus]) -> BatchFailed:
    """The run stopped at `exc`: that job's bag failed; the bags not done yet stay `skipped`."""
    failed = next((job.bag for job in jobs if describe_job(job) == exc.description), None)
    for status in statuses:
        if status.bag == failed and status.status == SKIPPED:
            status.status, status.reason = FAILED, exc.cause
            break
    return BatchFailed(str(exc), statuses)


# ------------------------------------------------------------------------------------------------ dry run
class DryRun:
    """What `dry_run_bags` found: per bag its status and alignment report (None where it failed)."""

    def __init__(self, statuses: list[BagStatus], alignments: list[dict | None], seconds: float) -> None:
        self.statuses, self.alignments, self.seconds = statuses, alignments, seconds

    @property
    def failed(self) -> list[BagStatus]:
        return [s for s in self.statuses if s.status == FAILED]


def dry_run_bags(bags: Sequence[Path], recipe: Recipe, *, runner: RunnerConfig | None = None,
                 vcodec: str = DEFAULT_VCODEC, quiet: bool = False) -> DryRun:
    """Check the recipe against every bag and make the conversion's alignment pass, writing nothing; a bag that
    fails is reported, not raised."""
    t0 = time.perf_counter()
    if not bags:
        raise ConversionError("no bag given")
    require_some_stream(recipe)
    bags = [Path(b) for b in bags]
    checks = _check_all(bags, recipe, runner or RunnerConfig(), keep_going=True, hash_bags=False, quiet=quiet,
                        dry_run=True, vcodec=vcodec)
    statuses = []
    for bag, c in zip(bags, checks):
        if c.ok:
            eps = c.alignment["episodes"]
            statuses.append(BagStatus(str(bag), CHECKED, episodes=len(eps), frames=sum(e["frames"] for e in eps),
                                      sha256=c.sha256))
        else:
            statuses.append(BagStatus(str(bag), FAILED, reason=c.reason))
    return DryRun(statuses, [c.alignment for c in checks], time.perf_counter() - t0)


# ------------------------------------------------------------------------------------------------ many bags
def convert_bags(
    bags: Sequence[Path],
    recipe: Recipe,
    out: Path,
    *,
    repo_id: str | None = None,
    workers: int = 1,
    runner: RunnerConfig | None = None,
    overwrite: bool = False,
    vcodec: str = DEFAULT_VCODEC,
    quiet: bool = False,
    skip_failed: bool = False,
    resume: bool = False,
) -> ConversionSummary:
    """Convert `bags` (one episode each, or per the recipe's split) into one LeRobot dataset at `out`.

    `runner` says where bags convert (default: `workers` local processes). `skip_failed`: a bag that does not
    convert is listed in the summary's statuses, the others still make the dataset. `resume`: bags whose sha256 the
    dataset at `out` holds already are not converted again, the others are appended. Raises BatchFailed (naming the
    bag, every bag's status attached) when a bag stops the run or no bag converts; nothing is then written."""
    from .. import __version__
    from ..dataset_io.writing import ImageStats, merge_datasets, write_dataset_card, write_image_stats
    from .depth import DepthHistogram, write_depth_stats

    t0 = time.perf_counter()
    out = Path(out)
    runner = runner or RunnerConfig("process", workers)
    if resume and overwrite:
        raise UsageError("--resume and --overwrite: choose one (--resume appends to the dataset at --out, "
                         "--overwrite replaces it)")
    if not bags:
        raise ConversionError("no bag given")
    require_some_stream(recipe)
    bags = [Path(b) for b in bags]
    existing = load_existing(out, recipe) if resume and out.exists() else None
    if existing is None:
        refuse_existing(out, overwrite=overwrite, what="dataset")
    repo_id = repo_id or default_repo_id(out)

    checks = _check_all(bags, recipe, runner, keep_going=skip_failed, hash_bags=existing is not None, quiet=quiet)
    statuses: list[BagStatus] = []
    todo: list[int] = []
    for i, (bag, c) in enumerate(zip(bags, checks)):
        if not c.ok:
            statuses.append(BagStatus(str(bag), FAILED, reason=c.reason))
        elif existing is not None and c.sha256 in existing.shas:
            statuses.append(BagStatus(str(bag), ALREADY_PRESENT, sha256=c.sha256, **_held_by(existing, c.sha256)))
        else:
            statuses.append(BagStatus(str(bag), SKIPPED))  # until it converts
            todo.append(i)
    if existing is not None and not todo:
        return _summary_of(existing, repo_id, statuses, time.perf_counter() - t0)  # nothing new: nothing written
    if existing is not None:
        refuse_older_depth_format(existing)
    if not todo:
        raise BatchFailed(f"no bag converted: {_reasons(statuses)}", statuses)
    recipe = with_vocabularies(recipe, ([existing.vocabularies] if existing else [])
                               + [checks[i].categories for i in todo])
    one_here = len(todo) == 1 and runner.backend == "process"  # converts in this process: its frame bar shows

    with atomic_output(out, overwrite=overwrite or existing is not None, what="dataset") as final:
        parts_dir = final.parent / PARTS_DIR
        parts_dir.mkdir()
        parts = {i: parts_dir / f"bag_{i:04d}" for i in todo}
        local = runner.backend == "process"  # workers share this machine's disk: they write their part in place
        jobs = [BagJob(str(bags[i]), recipe, repo_id, vcodec, i, clock=checks[i].clock,
                       quiet=quiet or not one_here, sha256=checks[i].sha256,
                       dest=str(parts[i]) if local else None, keep_going=skip_failed) for i in todo]

        exact = existing is None or existing.depth is not None  # the histograms of every bag are at hand
        depth: dict[str, DepthHistogram] = dict(existing.depth) if existing is not None and exact else {}
        images: dict[str, ImageStats] = dict(existing.images) if existing is not None and exact else {}

        def arrived(_: int, result: BagResult) -> None:  # as each bag arrives: its files to disk, not memory
            result.unpack(parts[result.index])
            status = statuses[result.index]
            if result.ok:
                for key, hist in result.provenance.pop("_depth_histograms").items():
                    depth.setdefault(key, DepthHistogram()).merge(hist)
                for key, stats in result.provenance.pop("_image_stats").items():
                    images.setdefault(key, ImageStats()).merge(stats)
                eps = result.provenance["episodes"]
                status.status, status.sha256 = CONVERTED, result.provenance["sha256"]
                status.episodes, status.frames = len(eps), sum(e["frames"] for e in eps)
            else:
                status.status, status.reason = FAILED, result.reason

        try:
            results = run_jobs(convert_bag_job, jobs, runner, describe=describe_job, init=worker_init,
                               progress=not quiet and not one_here, desc="convert bags", unit="bag",
                               postfix=_failed_postfix if skip_failed else None, on_result=arrived)
        except JobFailed as exc:
            raise _stopped(exc, jobs, statuses) from None
        good = [r for r in results if r.ok]
        if not good:
            raise BatchFailed(f"no bag converted: {_reasons(statuses)}", statuses)
        provenances = [r.provenance for r in good]
        inputs = ([existing.root] if existing else []) + [parts[r.index] for r in good]
        if len(inputs) == 1:
            inputs[0].rename(final)
        else:
            merge_datasets(inputs, final, repo_id, progress=not quiet)
        if len(inputs) > 1 and exact:  # LeRobot's merge averages quantiles; the merged histograms are exact
            write_depth_stats(final, depth)
            write_image_stats(final, images)
        if exact:
            save_stats_state(final, depth, images)
        provenance = _provenance(recipe, existing, provenances, __version__)
        (final / CONVERSION_FILE).write_text(json.dumps(provenance, indent=1, default=json_default))
        (final / RECIPE_COPY_FILE).write_text(recipe.to_yaml())
        write_dataset_card(
            final,
            repo_id=repo_id,
            provenance=card_lines(provenance),
            description=f"Task: {recipe.task}",
            tags=["rosbag"],
        )
        info = json.loads((final / "meta" / "info.json").read_text())
    return ConversionSummary(
        out=out,
        repo_id=repo_id,
        episodes=info["total_episodes"],
        frames=info["total_frames"],
        features=info["features"],
        provenance=provenance,
        seconds=time.perf_counter() - t0,
        statuses=statuses,
    )


def _failed_postfix(done: list[BagResult]) -> str:
    return f"failed {sum(not r.ok for r in done)}"


def _reasons(statuses: list[BagStatus]) -> str:
    return "; ".join(f"{s.bag}: {s.reason}" for s in statuses if s.status == FAILED)


def _held_by(existing: ExistingDataset, sha: str) -> dict[str, int]:
    bag = next(b for b in existing.provenance["bags"] if b["sha256"] == sha)
    return {"episodes": len(bag["episodes"]), "frames": sum(e["frames"] for e in bag["episodes"])}


def _provenance(recipe: Recipe, existing: ExistingDataset | None, new: list[dict[str, Any]],
                version: str) -> dict[str, Any]:
    """meta/conversion.json: the recipe, and per bag (the dataset's earlier ones first) its hash, topics, clock,
    skews and episodes, numbered as the merged dataset numbers them."""
    now = round(time.time(), 3)
    provenance: dict[str, Any] = {
        "tool": f"oneshot-lerobot {version}",
        "created_unix": existing.provenance.get("created_unix", now) if existing else now,
        "fps": recipe.fps,
        "task": recipe.task,
        "recipe": recipe.to_dict(),
        "recipe_source": recipe.source,
        "bags": list(existing.provenance["bags"]) if existing else [],
    }
    if existing is not None:
        provenance["updated_unix"] = now
    episode_index = sum(len(b["episodes"]) for b in provenance["bags"])
    for prov in new:
        for ep in prov["episodes"]:
            ep["episode_index"] = episode_index
            episode_index += 1
        provenance["bags"].append(prov)
    bags = provenance["bags"]
    provenance["cameras"] = {k: v for prov in bags for k, v in prov["cameras"].items()}
    provenance["categories"] = {k: v for prov in bags for k, v in prov["categories"].items()}
    return provenance


def _summary_of(existing: ExistingDataset, repo_id: str, statuses: list[BagStatus],
                seconds: float) -> ConversionSummary:
    info = existing.info
    return ConversionSummary(out=existing.root, repo_id=repo_id, episodes=info["total_episodes"],
                             frames=info["total_frames"], features=info["features"],
                             provenance=existing.provenance, seconds=seconds, statuses=statuses)
