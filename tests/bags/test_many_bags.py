"""Many bags, as a lab converts them: every backend gives the same bytes, a folder stands for its bags,
--skip-failed / --resume / --dry-run / --json, and a crash or Ctrl-C under either backend names the bag and leaves
nothing at --out."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from oneshot_lerobot.bags.batch import BatchFailed
from oneshot_lerobot.bags.checks import sha256_of
from oneshot_lerobot.bags.convert import convert_bags, dry_run_bags
from oneshot_lerobot.bags.discover import expand_bags
from oneshot_lerobot.bags.recipe import parse_recipe
from oneshot_lerobot.bags.writer import BagWriter
from oneshot_lerobot.parallel import RunnerConfig
from tests.conftest import REPO_ROOT, sigint_as_in_a_terminal

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
S = 1_000_000_000
RECIPE_TEXT = """version: 1
fps: 30
task: test
cameras:
  cam:
    rgb: {topic: /cam/image, stamp: header}
streams:
  - {key: observation.force, topic: /ft, field: wrench, stamp: header, max_age: 0.5}
  - {key: ground_truth.phase, topic: /phase, dtype: category, stamp: log, max_age: 5.0, required: false}
"""
RUNNERS = [RunnerConfig("process", 1), RunnerConfig("process", 2), RunnerConfig("ray", 2)]
PHASES = ("reach", "grasp", "lift", "place")


def _bag(path: Path, seed: int, *, frames: int = 24, fmt: str = "ros1", backwards_at: int | None = None) -> Path:
    """A small bag: 64x48 RGB (SVT-AV1's comfortable minimum) and a wrench at 30 Hz, a phase string now and then
    (each bag its own phases, so the category vocabulary is built across bags); content differs per seed."""
    yy, xx = np.mgrid[0:48, 0:64]
    with BagWriter(path, fmt) as w:
        for k in range(frames):
            stamp = S + k * S // 30
            if backwards_at is not None and k == backwards_at:
                stamp -= S // 5
            img = np.stack([(xx * 4 + k * 3 + 40 * seed) % 256, (yy * 5 + k) % 256,
                            np.full_like(xx, (20 * seed + k) % 256)], axis=-1).astype(np.uint8)
            w.write_image("/cam/image", log_ns=S + k * S // 30 + 20_000_000, stamp_ns=stamp, frame_id="cam",
                          image=img, encoding="rgb8")
            w.write_wrench("/ft", log_ns=S + k * S // 30, stamp_ns=S + k * S // 30, frame_id="ft",
                           force=(seed, 0, k), torque=(0, 0, 0.1 * seed))
            if k % 10 == 0:
                w.write_string("/phase", log_ns=S + k * S // 30, text=PHASES[(seed + k // 10) % len(PHASES)])
    return path


def _truncated(path: Path) -> Path:
    full = _bag(path.with_name("full_" + path.name), 9, frames=60)
    path.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    full.unlink()
    return path


@pytest.fixture()
def recipe_file(tmp_path) -> Path:
    path = tmp_path / "r.yaml"
    path.write_text(RECIPE_TEXT)
    return path


def _recipe():
    import yaml

    return parse_recipe(yaml.safe_load(RECIPE_TEXT))


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run([*ONESHOT, "convert", *args], capture_output=True, text=True, cwd=REPO_ROOT, env=env,
                          timeout=timeout)


def _files(root: Path, *folders: str) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for f in folders for p in sorted((root / f).rglob("*"))
            if p.is_file()}


def _no_partials(folder: Path) -> bool:
    return not [p for p in folder.iterdir() if ".partial" in p.name]


# ------------------------------------------------------------------------------------------------ one runner
def test_same_bags_give_the_same_bytes_on_every_backend_and_worker_count(tmp_path):
    bags = [_bag(tmp_path / f"b{i}.bag", i, frames=20 + 4 * i) for i in range(3)]
    outs = {}
    for runner in RUNNERS:
        out = tmp_path / f"ds_{runner.backend}_{runner.workers}"
        summary = convert_bags(bags, _recipe(), out, repo_id="local/same", runner=runner, quiet=True)
        assert summary.episodes == 3 and [s.status for s in summary.statuses] == ["converted"] * 3
        outs[runner.describe()] = out
    first, *others = outs.values()
    data = _files(first, "data", "videos")
    assert any(k.endswith(".parquet") for k in data) and any(k.endswith(".mp4") for k in data)
    stats = json.loads((first / "meta" / "stats.json").read_text())
    prov = json.loads((first / "meta" / "conversion.json").read_text())
    assert prov["categories"]["ground_truth.phase"] == ["reach", "grasp", "lift", "place"]  # across the bags
    for out in others:
        assert _files(out, "data", "videos") == data, out.name  # parquet and video bytes, bit for bit
        assert json.loads((out / "meta" / "stats.json").read_text()) == stats
        other = json.loads((out / "meta" / "conversion.json").read_text())
        for a, b in zip(prov["bags"], other["bags"]):
            assert {k: v for k, v in a.items() if k != "convert_seconds"} == \
                   {k: v for k, v in b.items() if k != "convert_seconds"}


@pytest.mark.parametrize("runner", RUNNERS[1:], ids=lambda r: r.describe())
def test_a_bag_that_fails_while_converting_stops_the_run_and_is_named(tmp_path, runner):
    """Stamps that go backwards at message 12 pass the up-front checks (they read the first messages) and fail in
    the conversion pass: the run stops, names the bag, and leaves nothing at --out."""
    bags = [_bag(tmp_path / "a.bag", 0), _bag(tmp_path / "back.bag", 1, backwards_at=12), _bag(tmp_path / "c.bag", 2)]
    out = tmp_path / "ds"
    with pytest.raises(BatchFailed) as err:
        convert_bags(bags, _recipe(), out, runner=runner, quiet=True)
    message = str(err.value)
    assert message.startswith(f"bag {bags[1]} failed:") and "stamps go backwards at message 12" in message
    assert "\n" not in message
    assert [s.status for s in err.value.statuses][1] == "failed"
    assert not out.exists() and _no_partials(tmp_path)


def _long_bags(tmp_path: Path) -> list[Path]:
    return [_bag(tmp_path / f"long{i}.bag", i, frames=900) for i in range(2)]


def _start(tmp_path: Path, recipe_file: Path, *extra: str) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "ds"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen([*ONESHOT, "convert", *map(str, _long_bags(tmp_path)), "--recipe", str(recipe_file),
                             "--out", str(out), "--quiet", "--workers", "2", *extra], cwd=REPO_ROOT, env=env,
                            preexec_fn=sigint_as_in_a_terminal, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 120
    while time.time() < deadline and _no_partials(tmp_path) and proc.poll() is None:
        time.sleep(0.05)
    assert not _no_partials(tmp_path), "the conversion never started"
    return proc, out


def _bag_workers(pid: int, backend: str, timeout_s: float = 60.0) -> list:
    """The processes converting bags for the CLI at `pid`: its spawned workers, or Ray's task workers."""
    import psutil

    deadline = time.time() + timeout_s
    while time.time() < deadline:
        found = []
        for p in psutil.Process(pid).children(recursive=True):
            try:
                cmd = " ".join(p.cmdline())
            except psutil.Error:
                continue
            if backend == "process" and "multiprocessing.spawn" in cmd and "resource_tracker" not in cmd:
                found.append(p)
            elif backend == "ray" and cmd.startswith("ray::_ray_task"):
                found.append(p)
        if found:
            return found
        time.sleep(0.1)
    raise AssertionError(f"no {backend} worker of process {pid} found")


@pytest.mark.parametrize("backend", ["process", "ray"])
def test_a_worker_that_dies_stops_the_run_names_the_bag_and_leaves_nothing(tmp_path, recipe_file, backend):
    proc, out = _start(tmp_path, recipe_file, "--backend", backend)
    try:
        _bag_workers(proc.pid, backend)[0].kill()
        _, err = proc.communicate(timeout=180)
    finally:
        proc.kill()
    assert proc.returncode == 2, err
    line = err.strip().splitlines()[-1]
    assert "bag " in line and "long" in line and ("worker process died" in line or "Ray worker failed" in line), line
    assert not out.exists() and _no_partials(tmp_path)


def test_ctrl_c_with_two_workers_leaves_nothing(tmp_path, recipe_file):
    proc, out = _start(tmp_path, recipe_file)
    _bag_workers(proc.pid, "process")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert not out.exists() and _no_partials(tmp_path)


# ------------------------------------------------------------------------------------------------ many bags
def test_a_folder_stands_for_the_bags_inside_it_by_name(tmp_path, recipe_file):
    folder = tmp_path / "lab"
    folder.mkdir()
    _bag(folder / "b_second.bag", 1)
    _bag(folder / "a_first", 0, fmt="mcap")  # a ROS2 bag folder: one bag, not a folder of bags
    _bag(folder / ".c_hidden.bag", 2)  # a hidden entry (a recording in progress) is not a bag
    (folder / "notes.txt").write_text("not a bag")
    bags, notes = expand_bags([folder, folder / "a_first"])
    assert bags == [folder / "a_first", folder / "b_second.bag", folder / "a_first"]
    assert notes == [f"found 2 bag(s) in {folder}"]
    proc = _cli(str(folder), "--recipe", str(recipe_file), "--out", str(tmp_path / "ds"), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert f"found 2 bag(s) in {folder}" in proc.stdout and "2 episode(s)" in proc.stdout
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = _cli(str(empty), "--recipe", str(recipe_file), "--out", str(tmp_path / "ds2"), "--quiet")
    assert proc.returncode == 2 and f"no bags in the folder {empty}" in proc.stderr.strip().splitlines()[-1]


def test_skip_failed_converts_the_others_and_lists_the_broken_bag(tmp_path, recipe_file):
    folder = tmp_path / "lab"
    folder.mkdir()
    _bag(folder / "a.bag", 0)
    _truncated(folder / "b_cut.bag")
    _bag(folder / "c.bag", 2)
    out = tmp_path / "ds"
    proc = _cli(str(folder), "--recipe", str(recipe_file), "--out", str(out), "--quiet")
    assert proc.returncode == 2 and "b_cut.bag" in proc.stderr and "truncated or corrupt" in proc.stderr
    assert not out.exists() and _no_partials(tmp_path)  # without --skip-failed: nothing

    proc = _cli(str(folder), "--recipe", str(recipe_file), "--out", str(out), "--quiet", "--skip-failed")
    assert proc.returncode == 2, proc.stderr
    failed = [line for line in proc.stdout.splitlines() if line.strip().startswith("failed")]
    assert len(failed) == 1 and "b_cut.bag" in failed[0] and "truncated or corrupt" in failed[0]
    assert "1 of 3 bag(s) did not convert" in proc.stderr.strip().splitlines()[-1]
    prov = json.loads((out / "meta" / "conversion.json").read_text())
    assert [b["bag"] for b in prov["bags"]] == ["a.bag", "c.bag"]
    assert json.loads((out / "meta" / "info.json").read_text())["total_episodes"] == 2


def test_resume_converts_only_the_new_bags_and_appends_them(tmp_path, recipe_file):
    bags = [_bag(tmp_path / f"b{i}.bag", i, frames=20 + 3 * i) for i in range(3)]
    out = tmp_path / "ds"
    convert_bags(bags[:2], _recipe(), out, repo_id="local/r", quiet=True)  # the run that was cut off
    refused = _cli(*map(str, bags), "--recipe", str(recipe_file), "--out", str(out), "--quiet")
    assert refused.returncode == 2 and "--overwrite" in refused.stderr  # no flag: an existing output is refused
    proc = _cli(*map(str, bags), "--recipe", str(recipe_file), "--out", str(out), "--repo-id", "local/r",
                "--resume", "--json", "--quiet")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert [b["status"] for b in summary["bags"]] == ["already_present", "already_present", "converted"]
    assert [b["sha256"] for b in summary["bags"]] == [sha256_of(b) for b in bags]
    assert summary["totals"]["episodes"] == 3
    prov = json.loads((out / "meta" / "conversion.json").read_text())
    assert [b["bag"] for b in prov["bags"]] == ["b0.bag", "b1.bag", "b2.bag"]
    assert [e["episode_index"] for b in prov["bags"] for e in b["episodes"]] == [0, 1, 2]
    # the same dataset as converting the three at once: data, exact image statistics, the category vocabulary
    fresh = tmp_path / "fresh"
    convert_bags(bags, _recipe(), fresh, repo_id="local/r", quiet=True)
    assert prov["categories"] == json.loads((fresh / "meta" / "conversion.json").read_text())["categories"]
    stats, fresh_stats = (json.loads((d / "meta" / "stats.json").read_text()) for d in (out, fresh))
    assert stats["observation.images.cam"] == fresh_stats["observation.images.cam"]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    a, b = LeRobotDataset("local/r", root=out), LeRobotDataset("local/r", root=fresh)
    assert len(a) == len(b) == sum(20 + 3 * i for i in range(3))
    for key in ("observation.force", "ground_truth.phase", "episode_index", "timestamp"):
        np.testing.assert_array_equal(np.asarray(a.hf_dataset[key]), np.asarray(b.hf_dataset[key]))
    # everything there already: nothing to do, nothing rewritten
    before = (out / "meta" / "info.json").stat().st_mtime_ns
    again = _cli(*map(str, bags), "--recipe", str(recipe_file), "--out", str(out), "--resume", "--quiet")
    assert again.returncode == 0, again.stderr
    assert "3 already present" in again.stdout and (out / "meta" / "info.json").stat().st_mtime_ns == before
    # another recipe is refused: the episodes would not mean the same
    other = tmp_path / "other.yaml"
    other.write_text(RECIPE_TEXT.replace("fps: 30", "fps: 15"))
    proc = _cli(*map(str, bags), "--recipe", str(other), "--out", str(out), "--resume", "--quiet")
    assert proc.returncode == 2 and "the recipe differs" in proc.stderr and "fps" in proc.stderr


def test_dry_run_reports_what_the_conversion_makes_and_writes_nothing(tmp_path, recipe_file):
    bags = [_bag(tmp_path / "a.bag", 0), _truncated(tmp_path / "b_cut.bag"), _bag(tmp_path / "c.bag", 2, frames=31)]
    out = tmp_path / "ds"
    proc = _cli(*map(str, bags), "--recipe", str(recipe_file), "--out", str(out), "--dry-run", "--quiet")
    assert proc.returncode == 2, proc.stderr  # one bag would fail
    assert not out.exists() and _no_partials(tmp_path)
    assert f"{bags[1]}: FAILED:" in proc.stdout and "truncated or corrupt" in proc.stdout
    assert "dry run: 2 of 3 bag(s) would convert, 1 would fail; nothing was written" in proc.stdout
    row = next(line.split() for line in proc.stdout.splitlines() if line.strip().startswith("observation.force"))
    assert row[1:] == ["24", "0", "0", "0", "0"]  # fresh held stale missing dropped
    # the report is the one the conversion writes, stream by stream
    dry = dry_run_bags([bags[0], bags[2]], _recipe(), runner=RunnerConfig("process", 2), quiet=True)
    convert_bags([bags[0], bags[2]], _recipe(), out, quiet=True)
    prov = json.loads((out / "meta" / "conversion.json").read_text())
    for alignment, bag in zip(dry.alignments, prov["bags"]):
        assert alignment["sha256"] == bag["sha256"]
        assert alignment["episodes"] == [{k: v for k, v in e.items() if k != "episode_index"} for e in bag["episodes"]]


def test_json_is_the_only_thing_on_stdout(tmp_path, recipe_file):
    bags = [_bag(tmp_path / "a.bag", 0), _truncated(tmp_path / "b_cut.bag"), _bag(tmp_path / "c.bag", 1)]
    out = tmp_path / "ds"
    proc = _cli(*map(str, bags), "--recipe", str(recipe_file), "--out", str(out), "--skip-failed", "--json",
                "--workers", "2")
    assert proc.returncode == 2, proc.stderr
    summary = json.loads(proc.stdout)  # all of stdout is one JSON document
    assert summary["out"] == str(out) and summary["ok"] is False
    assert [b["status"] for b in summary["bags"]] == ["converted", "failed", "converted"]
    failed = summary["bags"][1]
    assert "truncated or corrupt" in failed["reason"] and failed["sha256"] is None
    assert summary["bags"][0]["frames"] == 24 and summary["bags"][0]["sha256"] == sha256_of(bags[0])
    assert summary["totals"] == {"bags": 3, "converted": 2, "already_present": 0, "failed": 1, "skipped": 0,
                                 "checked": 0, "episodes": 2, "frames": 48}
    assert "convert bags" in proc.stderr  # the progress went to stderr
    # a run stopped by a bad bag still says, in JSON, what became of each bag
    proc = _cli(*map(str, bags), "--recipe", str(recipe_file), "--out", str(tmp_path / "ds2"), "--json", "--quiet")
    summary = json.loads(proc.stdout)
    assert proc.returncode == 2 and summary["out"] is None and "b_cut.bag" in summary["error"]
    assert [b["status"] for b in summary["bags"]] == ["skipped", "failed", "skipped"]
    # the dry run too
    proc = _cli(*map(str, bags), "--recipe", str(recipe_file), "--dry-run", "--json", "--quiet")
    summary = json.loads(proc.stdout)
    assert [b["status"] for b in summary["bags"]] == ["checked", "failed", "checked"]
    assert summary["bags"][0]["alignment"]["episodes"][0]["frames"] == 24
