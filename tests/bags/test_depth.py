"""The depth codec (`bags/depth.py`): every millimetre survives packing, whatever form the frame comes back in (bytes,
LeRobot's float tensor, the policy's batch, the PNG bytes perception decodes), legacy 16-bit frames still read, and
the statistics describe the packed image and the exact millimetres."""

from __future__ import annotations

import io
import types
from pathlib import Path

import numpy as np
import pytest

from oneshot_lerobot.bags.depth import (
    BYTE_MAX,
    STATS_STRIDE,
    DepthHistogram,
    depth_feature,
    depth_frame_value,
    depth_to_mm,
    pack_depth,
)

EVERY_MM = np.arange(1 << 16, dtype=np.uint16).reshape(256, 256)  # 0 .. 65535, each once


def _as_lerobot_returns(packed: np.ndarray):
    """What `LeRobotDataset[i]` gives for an image: float32 (3, H, W) = byte / 255 (torchvision's to_tensor)."""
    import torch

    return torch.from_numpy(packed).permute(2, 0, 1).to(torch.float32) / BYTE_MAX


def test_every_millimetre_round_trips_in_every_form():
    import torch

    from oneshot_lerobot.policies.oneshot.modeling_oneshot import depth_to_uint16_mm
    from oneshot_lerobot.policies.oneshot.processor_oneshot import pack_depth_rgb, unpack_depth_rgb

    packed = pack_depth(EVERY_MM)
    assert packed.dtype == np.uint8 and packed.shape == (256, 256, 3)
    assert np.array_equal(packed[..., 2], np.minimum(EVERY_MM >> 4, 255))  # the preview channel
    assert np.array_equal(pack_depth_rgb(EVERY_MM), packed)  # lerobot-eval's packing is the same codec
    tensor = _as_lerobot_returns(packed)
    for form in (packed, packed.transpose(2, 0, 1), tensor, tensor.numpy(), tensor.numpy().transpose(1, 2, 0)):
        got = depth_to_mm(form)
        assert got.dtype == np.uint16 and np.array_equal(got, EVERY_MM)
    assert np.array_equal(depth_to_uint16_mm(tensor), EVERY_MM)
    assert np.array_equal(unpack_depth_rgb(tensor[None]).numpy()[0], EVERY_MM.astype(np.int32))
    assert unpack_depth_rgb(tensor).dtype == torch.int32


def test_legacy_single_channel_frames_still_read():
    """Datasets written before stored (H, W, 1) 16-bit PNGs; LeRobot returned them as int16 (1, H, W)."""
    legacy = EVERY_MM.view(np.int16)[None]
    assert legacy.min() < 0  # above 32767 mm the int16 reads negative ...
    assert np.array_equal(depth_to_mm(legacy), EVERY_MM)  # ... and comes back exact
    assert np.array_equal(depth_to_mm(EVERY_MM), EVERY_MM)
    assert np.array_equal(depth_to_mm(EVERY_MM.astype(np.int32)[None]), EVERY_MM)
    with pytest.raises(ValueError, match="depth frame"):
        depth_to_mm(np.zeros((4, 5, 6), np.uint8))


def test_perception_decodes_the_png_bytes_a_dataset_holds():
    """LeRobot writes the frame with PIL as an RGB PNG; perception decodes the bytes with OpenCV (BGR order)."""
    import PIL.Image

    from oneshot_lerobot.perception.errors import PerceptionError
    from oneshot_lerobot.perception.frames import _decode_depth

    src = types.SimpleNamespace(data_paths=(Path("file-000.parquet"),))

    def png(image: PIL.Image.Image) -> bytes:
        buf = io.BytesIO()
        image.save(buf, format="PNG")
        return buf.getvalue()

    image = depth_frame_value(EVERY_MM)
    assert image.mode == "RGB"
    assert np.array_equal(_decode_depth(src, 0, png(image)), EVERY_MM)
    legacy = PIL.Image.fromarray(EVERY_MM)  # mode I;16, the earlier format
    assert np.array_equal(_decode_depth(src, 0, png(legacy)), EVERY_MM)
    with pytest.raises(PerceptionError, match="does not decode"):
        _decode_depth(src, 3, b"not a png")


def test_feature_declares_the_encoding():
    feature = depth_feature(48, 64)
    assert feature["dtype"] == "image" and feature["shape"] == (48, 64, 3)
    assert feature["info"]["unit"] == "mm" and feature["info"]["encoding"] == "rgb_packed_mm"
    assert feature["info"]["invalid"] == 0 and "256" in feature["info"]["decode"]


def test_statistics_are_the_packed_images_and_the_exact_millimetres():
    from oneshot_lerobot.dataset_io.writing import ImageStats

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 65536, (48, 64), dtype=np.uint16) for _ in range(3)]
    frames[1][5, 7] = 0  # a pixel off the sampling grid: min and max see every pixel
    frames[2][5, 7] = 65535
    hist, packed = DepthHistogram(), ImageStats(3)
    for f in frames:
        hist.add(f)
        packed.add(pack_depth(f[::STATS_STRIDE // 2, ::STATS_STRIDE // 2]))  # ImageStats samples every 2nd pixel
    assert hist.packed_stats() == packed.stats()  # exact: each channel is a function of mm
    assert np.array(hist.packed_stats()["mean"]).shape == (3, 1, 1)
    mm = hist.stats()
    sampled = np.concatenate([f[::STATS_STRIDE, ::STATS_STRIDE].ravel() for f in frames]).astype(np.float64)
    assert mm["min"] == 0 and mm["max"] == 65535 and mm["count"] == 3
    assert mm["mean"] == pytest.approx(sampled.mean()) and mm["std"] == pytest.approx(sampled.std())
    for name, q in (("q01", 0.01), ("q50", 0.5), ("q99", 0.99)):  # the smallest mm at which the CDF reaches q
        assert mm[name] == np.quantile(sampled, q, method="inverted_cdf"), name
    assert DepthHistogram().stats() == {} and DepthHistogram().packed_stats() == {}


def test_resume_refuses_a_dataset_in_the_earlier_depth_format(tmp_path):
    from oneshot_lerobot.bags.episode_writer import ConversionError
    from oneshot_lerobot.bags.resume import ExistingDataset, refuse_older_depth_format

    old = {"dtype": "image", "shape": [48, 64, 1], "info": {"unit": "mm", "encoding": "png16", "invalid": 0}}
    with pytest.raises(ConversionError, match=r"earlier depth format \('png16'.*--overwrite"):
        refuse_older_depth_format(ExistingDataset(tmp_path, {}, {"features": {"observation.depth.kinect": old}}))
    refuse_older_depth_format(ExistingDataset(tmp_path, {}, {"features": {"observation.depth.kinect":
                                                                          depth_feature(48, 64)}}))
