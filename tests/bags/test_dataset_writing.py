"""What every converted dataset gets beside LeRobot's own files: true RGB statistics (LeRobot 0.4.4's streaming
encoder writes std ~0) and a dataset card with the conversion's provenance, for one bag and for merged bags."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from oneshot_lerobot.bags.convert import convert_bags, sha256_of
from oneshot_lerobot.bags.recipe import parse_recipe
from oneshot_lerobot.bags.writer import BagWriter
from oneshot_lerobot.dataset_io.writing import IMAGE_STATS_STRIDE, ImageStats, write_dataset_card

S = 1_000_000_000
H, W = 48, 64  # the smallest frames SVT-AV1 encodes comfortably
FRAMES = 45
KEY = "observation.images.cam"
RECIPE = {
    "version": 1,
    "fps": 30,
    "task": "watch the gradient move",
    "cameras": {"cam": {"rgb": {"topic": "/cam/image", "stamp": "header"}}},
    "streams": [{"key": "observation.force", "topic": "/ft", "field": "wrench", "required": False}],
}
MEAN_TOL, STD_TOL, RANGE_TOL = (
    0.01,
    0.01,
    0.06,
)  # decoded AV1 frames vs the frames written (lossy, smooth content)


def _frames(seed: int) -> list[np.ndarray]:
    """Smooth moving colour gradients (video-friendly, with a real spread of values on every channel)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    out = []
    for k in range(FRAMES):
        r = 127 + 100 * np.sin((xx + 2 * k + 10 * seed) / 9.0)
        g = 60 + 50 * np.cos((yy - k) / 7.0) + 40 * seed
        b = np.full_like(xx, 30 + 4 * k + 20 * seed)
        out.append(np.clip(np.stack([r, g, b], axis=-1), 0, 255).astype(np.uint8))
    return out


def _bag(path: Path, seed: int) -> Path:
    with BagWriter(path, "ros1") as w:
        for k, img in enumerate(_frames(seed)):
            t = S + k * S // 30
            w.write_image(
                "/cam/image", log_ns=t + 5_000_000, stamp_ns=t, frame_id="cam", image=img, encoding="rgb8"
            )
            w.write_wrench("/ft", log_ns=t, stamp_ns=t, frame_id="ft", force=(0, 0, k), torque=(0, 0, 0))
    return path


def _decoded_pixels(root: Path) -> np.ndarray:
    """Every pixel of every frame of the RGB videos, decoded with PyAV, as float64 in [0, 1], (n, 3)."""
    import av

    chunks = []
    for video in sorted((root / "videos" / KEY).rglob("*.mp4")):
        with av.open(str(video)) as container:
            for frame in container.decode(video=0):
                chunks.append(frame.to_ndarray(format="rgb24").reshape(-1, 3))
    return np.concatenate(chunks).astype(np.float64) / 255.0


def _assert_true_rgb_stats(root: Path, frames: int) -> None:
    stats = json.loads((root / "meta" / "stats.json").read_text())[KEY]
    pixels = _decoded_pixels(root)
    assert pixels.shape[0] == frames * H * W
    got = {k: np.asarray(v, dtype=np.float64) for k, v in stats.items()}
    for name in ("mean", "std", "min", "max", "q01", "q50", "q99"):
        assert got[name].shape == (3, 1, 1), name  # LeRobot's layout: per channel, (C, 1, 1)
    assert got["count"].tolist() == [frames]
    np.testing.assert_allclose(got["mean"].ravel(), pixels.mean(axis=0), atol=MEAN_TOL)
    np.testing.assert_allclose(got["std"].ravel(), pixels.std(axis=0), atol=STD_TOL)
    np.testing.assert_allclose(got["min"].ravel(), pixels.min(axis=0), atol=RANGE_TOL)
    np.testing.assert_allclose(got["max"].ravel(), pixels.max(axis=0), atol=RANGE_TOL)
    # the median of a sine's values sits where they are sparse: a few levels of coding noise move it most
    np.testing.assert_allclose(got["q50"].ravel(), np.quantile(pixels, 0.5, axis=0), atol=RANGE_TOL)
    assert (got["std"] > 0.02).all()  # LeRobot 0.4.4 alone writes ~0 here


def test_rgb_stats_of_one_bag_match_the_decoded_frames(tmp_path):
    out = tmp_path / "ds"
    summary = convert_bags([_bag(tmp_path / "a.bag", 0)], parse_recipe(RECIPE), out, quiet=True)
    _assert_true_rgb_stats(out, summary.frames)


def test_rgb_stats_of_merged_bags_match_the_decoded_frames_and_the_card_tells_the_provenance(tmp_path):
    bags = [_bag(tmp_path / "a.bag", 0), _bag(tmp_path / "b.bag", 2)]
    out = tmp_path / "ds"
    summary = convert_bags(bags, parse_recipe(RECIPE), out, quiet=True)
    assert summary.episodes == 2
    _assert_true_rgb_stats(out, summary.frames)

    card = (out / "README.md").read_text()
    assert card.startswith("---\n") and "- LeRobot" in card and "task_categories:" in card  # LeRobot's card
    assert "This dataset was created using [LeRobot]" in card and '"total_episodes": 2' in card
    assert "### Provenance" in card and "meta/conversion.json" in card and "meta/recipe.yaml" in card
    for bag in bags:
        assert f"`{bag.name}` (sha256 `{sha256_of(bag)[:12]}`" in card
    assert "`/cam/image`" in card and "`observation.force`" in card
    assert "  - episode 1: " in card and "stale" in card


def test_dataset_card_takes_any_provenance_lines(tmp_path):
    out = tmp_path / "ds"
    convert_bags([_bag(tmp_path / "a.bag", 1)], parse_recipe(RECIPE), out, quiet=True)
    path = write_dataset_card(
        out,
        repo_id="me/rollouts",
        provenance=["policy `p` (sha256 `abc`)", "  suite default"],
        description="Rollouts of a policy.",
        tags=["rollouts"],
    )
    card = path.read_text()
    assert path == out / "README.md"
    assert "Rollouts of a policy." in card and "- policy `p` (sha256 `abc`)\n  - suite default" in card
    assert "- rollouts" in card and "me/rollouts" in card


def test_image_stats_are_exact_on_their_sample():
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (9, 14, 3), dtype=np.uint8) for _ in range(5)]
    acc, other = ImageStats(), ImageStats()
    for f in frames[:3]:
        acc.add(f)
    for f in frames[3:]:
        other.add(f)
    acc.merge(other)
    sample = (
        np.concatenate([f[::IMAGE_STATS_STRIDE, ::IMAGE_STATS_STRIDE].reshape(-1, 3) for f in frames]) / 255.0
    )
    got = acc.stats()
    np.testing.assert_allclose(np.ravel(got["mean"]), sample.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(np.ravel(got["std"]), sample.std(axis=0), rtol=1e-12)
    np.testing.assert_allclose(np.ravel(got["min"]), sample.min(axis=0))
    np.testing.assert_allclose(np.ravel(got["max"]), sample.max(axis=0))
    assert got["count"] == [5]
    with pytest.raises(ValueError, match="uint8"):
        acc.add(frames[0].astype(np.float32))
