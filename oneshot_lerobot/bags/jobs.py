"""A bag as a job of the one runner (`parallel.run_jobs`): checking it, converting it, or dry-running it.

Jobs are dataclasses holding everything the work needs (the bag's path, the recipe, the clock the checks found),
so a result is a function of its job alone: 1 worker, 2 workers or Ray give the same bytes.

Where a converted bag goes: with `dest` (the process backend: the worker runs on the driver's machine) the worker
writes its one-bag dataset straight into that folder of the driver's staging area, so a bag of gigabytes never
travels through memory; without it (Ray: the worker may run on another node, where the driver's folders do not
exist) it converts into a temporary folder of its own and returns the dataset as the bytes of an uncompressed tar
(videos and PNGs are compressed already), which the driver unpacks into its staging area (`BagResult.unpack`).

With `keep_going` (`--skip-failed`, `--dry-run`) a bag that cannot be converted comes back as a failed result with
its one-line reason instead of stopping every other job.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..parallel import one_line_reason, pack_folder, unpacked
from .checks import BagCheck, check_bag, sha256_of
from .clocks import BagClock
from .recipe import Recipe

PART_DIR = "part"  # in a worker's scratch folder: its one-bag dataset (packed alone with parallel.pack_folder)
SCRATCH_PREFIX = "oneshot-bag-"
DRY_RUN_REPO_ID = "local/dry-run"


def describe_job(job: CheckJob | BagJob) -> str:
    """How errors name a bag job: the bag's path as given (unique in a run, unlike its name)."""
    return f"bag {job.bag}"


def worker_init() -> None:
    """Once per worker: no per-file bars from `datasets`, SVT-AV1's banner off (the conversion's own bars say it)."""
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole configuration at "info"; errors only
    import datasets

    datasets.disable_progress_bars()


# ------------------------------------------------------------------------------------------------ checks
@dataclass(frozen=True)
class CheckJob:
    """Check one bag against the recipe; with `dry_run`, also make the conversion's alignment pass."""

    bag: str
    recipe: Recipe
    hash_bag: bool = False  # --resume: the sha256 tells whether the bag is in the dataset already
    keep_going: bool = False
    dry_run: bool = False
    vcodec: str = "libsvtav1"


def check_bag_job(job: CheckJob) -> BagCheck:
    try:
        check = check_bag(Path(job.bag), job.recipe, hash_bag=job.hash_bag and not job.dry_run)
        if job.dry_run:
            check.alignment = dry_run_alignment(Path(job.bag), job.recipe, check.clock, job.vcodec)
            check.sha256 = check.alignment["sha256"]
        return check
    except Exception as exc:  # noqa: BLE001 - with keep_going, any failure of this bag is its result
        if not job.keep_going:
            raise
        return BagCheck(job.bag, False, reason=one_line_reason(exc))


def dry_run_alignment(bag: Path, recipe: Recipe, clock: BagClock | None, vcodec: str) -> dict[str, Any]:
    """The conversion's pass without writing: episodes (frames, span, per stream fresh/held/stale/missing frames
    and dropped samples), the bag's duration, its clock, optional topics it lacks."""
    from concurrent.futures import ThreadPoolExecutor

    from ..constants import NS_PER_S
    from .episode_writer import BagToDataset

    with ThreadPoolExecutor(max_workers=1) as hasher:  # hashing overlaps the pass (hashlib frees the GIL)
        digest = hasher.submit(sha256_of, bag)
        writer = BagToDataset(bag, recipe, Path(os.devnull), DRY_RUN_REPO_ID, vcodec=vcodec, clock=clock,
                              dry_run=True)
        writer.run()
        sha = digest.result()
    return {
        "bag": bag.name,
        "path": str(bag.resolve()),
        "sha256": sha,
        "duration_s": round(writer.duration_ns / NS_PER_S, 6),
        "clock": writer.clock.to_dict(),
        "episodes": writer.episodes,
        "missing_optional_topics": sorted(
            s.topic for s in recipe.streams if not s.required and s.topic not in writer.topics_in_bag
        ),
    }


# ------------------------------------------------------------------------------------------------ conversion
@dataclass(frozen=True)
class BagJob:
    """Convert one checked bag into a one-bag dataset (written at `dest`, or returned as bytes)."""

    bag: str
    recipe: Recipe  # with every category vocabulary fixed across the bags
    repo_id: str
    vcodec: str
    index: int  # the bag's place in the run (its part's name)
    clock: BagClock | None = None
    quiet: bool = True  # no per-bag frame bar (it is shown only when one bag converts in this process)
    sha256: str | None = None  # known already (--resume hashed it): not hashed again
    dest: str | None = None
    keep_going: bool = False


@dataclass
class BagResult:
    """A converted bag (its provenance, its dataset's place or bytes), or why it did not convert."""

    index: int
    ok: bool
    reason: str | None = None
    provenance: dict[str, Any] | None = None
    bundle: bytes | None = None  # tar of `part/`: the one-bag dataset, when the worker could not write at dest

    def unpack(self, part: Path) -> None:
        """Write the bundle's dataset at `part` (which must not exist) and let the bytes go."""
        if self.bundle is None:
            return
        with unpacked(self.bundle, part.parent) as tmp:
            tmp.rename(part)
        self.bundle = None


def convert_bag_job(job: BagJob) -> BagResult:
    """The runner's job function: one bag into its one-bag dataset, at `dest` or as bytes."""
    from .convert import write_bag_dataset

    scratch = None if job.dest else Path(tempfile.mkdtemp(prefix=SCRATCH_PREFIX))
    root = Path(job.dest) if job.dest else scratch / PART_DIR
    try:
        provenance = write_bag_dataset(Path(job.bag), job.recipe, root, job.repo_id, vcodec=job.vcodec,
                                       progress_position=0, quiet=job.quiet, clock=job.clock, sha256=job.sha256)
        return BagResult(job.index, True, provenance=provenance, bundle=pack_folder(root) if scratch else None)
    except Exception as exc:  # noqa: BLE001 - with keep_going, any failure of this bag is its result
        if job.dest:
            shutil.rmtree(job.dest, ignore_errors=True)  # no half-written part beside the good ones
        if not job.keep_going:
            raise
        return BagResult(job.index, False, reason=one_line_reason(exc))
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
