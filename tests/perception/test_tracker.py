"""track_episode end to end on a recorded, converted twin demonstration (seed 0, 20 balls, 640x480), its saved form,
the frame reader against LeRobot's own, and the errors for inputs perception cannot use."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from oneshot_lerobot.dataset_io.reading import DatasetError
from oneshot_lerobot.geometry import rotation_angle
from oneshot_lerobot.perception import (
    PerceptionError,
    TrackedEpisode,
    load_objects,
    parse_objects,
    track_episode,
)
from tests.perception.conftest import TWIN_OBJECTS, shallow_copy


def _angle_deg(q_a, q_b):
    """deg between quaternions of the same order (the poses' x y z w)."""
    return np.degrees(rotation_angle(q_a, q_b))

GT = {"scoop": "ground_truth.scoop_pose", "source": "ground_truth.source_pose", "target": "ground_truth.target_pose"}


def _ground_truth(root):
    import pyarrow.parquet as pq

    table = pq.read_table(next((root / "data").glob("chunk-*/file-*.parquet")), columns=list(GT.values()))
    return {oid: np.asarray(table.column(k).to_pylist(), dtype=float) for oid, k in GT.items()}


def test_accuracy_and_status(demo_dataset, demo_tracks):
    te = demo_tracks
    gt = _ground_truth(demo_dataset)
    assert te.n_frames == len(gt["scoop"]) and te.fps == 30
    assert set(te.tracks) == {"scoop", "source", "target"}
    for oid, tr in te.tracks.items():
        assert tr.poses.shape == (te.n_frames, 7) and tr.confidence.shape == tr.status.shape == (te.n_frames,)
        assert set(tr.status) <= {"seen", "interpolated", "held", "lost"}
        assert np.all((tr.confidence >= 0) & (tr.confidence <= 1))
        lost = tr.status == "lost"
        assert np.all(np.isnan(tr.poses[lost])) and np.all(tr.confidence[lost] == 0)
        assert np.all(np.isfinite(tr.poses[~lost]))
        np.testing.assert_allclose(np.linalg.norm(tr.poses[~lost, 3:], axis=1), 1.0, atol=1e-9)
        used = np.isin(tr.status, ("seen", "interpolated"))
        pos = np.linalg.norm(tr.poses[used, :3] - gt[oid][used, :3], axis=1) * 1000
        rot = _angle_deg(tr.poses[used, 3:], gt[oid][used, 3:])
        assert np.sqrt(np.mean(pos**2)) < 10.0 and np.sqrt(np.mean(rot**2)) < 5.0, oid
        seen = tr.status == "seen"
        pos_seen = np.linalg.norm(tr.poses[seen, :3] - gt[oid][seen, :3], axis=1) * 1000
        assert np.sqrt(np.mean(pos_seen**2)) < 4.0, oid
        assert pos_seen.max() < 15.0, oid
    # the containers stand in plain view (the forearm covers the source's marker during the pour); the handle's
    # marker turns edge-on while the scoop digs, and the flag's marker behind the bowl takes over while it pours
    assert te["target"].fraction("seen") > 0.95 and te["source"].fraction("seen") > 0.85
    assert 0.7 < te["scoop"].fraction("seen") < 0.98
    used = te["scoop"].marker_ids
    assert np.sum(used == 0) > 100 and np.sum(used == 3) > 10
    # the recorder takes each camera frame at or before its nominal time, so no converted frame repeats the one
    # before it (identical depth images would show it)
    assert te.repeated.mean() < 0.02
    assert te.frames_per_second > 5


def test_save_and_load(tmp_path, demo_tracks):
    path = demo_tracks.save(tmp_path / "tracks")
    assert {p.name for p in path.iterdir()} == {"tracks.npz", "tracks.json"}
    meta = json.loads((path / "tracks.json").read_text())
    assert meta["pose_names"] == ["x", "y", "z", "qx", "qy", "qz", "qw"] and meta["pose_frame"] == "world"
    assert meta["camera"]["K"][0][0] == 525.0 and meta["rules"]["max_gap"] > 0
    again = TrackedEpisode.load(path)
    assert again.n_frames == demo_tracks.n_frames and again.fps == demo_tracks.fps
    np.testing.assert_array_equal(again.repeated, demo_tracks.repeated)
    np.testing.assert_allclose(again.camera.world_from_camera, demo_tracks.camera.world_from_camera)
    for oid, tr in demo_tracks.tracks.items():
        other = again[oid]
        np.testing.assert_array_equal(other.poses, tr.poses)
        np.testing.assert_array_equal(other.confidence, tr.confidence)
        assert list(other.status) == list(tr.status)
        np.testing.assert_array_equal(other.marker_ids, tr.marker_ids)
    demo_tracks.save(path)  # overwrites
    with pytest.raises(PerceptionError, match="not a saved TrackedEpisode"):
        TrackedEpisode.load(tmp_path)


def test_frames_match_lerobot(demo_dataset):
    """The fast reader's frame i is LeRobotDataset's frame i: RGB bit for bit, depth millimetre for millimetre."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from oneshot_lerobot.bags.depth import depth_to_mm
    from oneshot_lerobot.perception.frames import episode_source, iter_rgbd

    ds = LeRobotDataset("local/x", root=demo_dataset, video_backend="pyav")
    src = episode_source(demo_dataset)
    assert src.length == len(ds)
    wanted = {0, 1, 2, 100, src.length - 1}
    for i, rgb, depth in iter_rgbd(src):
        if i in wanted:
            item = ds[i]
            theirs = np.rint(item["observation.images.kinect"].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
            np.testing.assert_array_equal(rgb, theirs)
            np.testing.assert_array_equal(depth, depth_to_mm(item["observation.depth.kinect"]))


def test_markers_never_seen(demo_dataset):
    db = parse_objects({"objects": [{"id": "ladle", "class": "tool", "shape": "cylinder",
                                     "dimensions": {"radius": 0.02, "height": 0.2}, "mass": 0.1,
                                     "markers": [{"id": 7, "size": 0.03, "position": [0, 0, 0],
                                                  "quaternion_xyzw": [0, 0, 0, 1]}], "states": ["empty"]}]},
                       source="ladle.yaml")
    with pytest.raises(PerceptionError) as info:
        track_episode(demo_dataset, db, repo_id="local/demo")
    message = str(info.value)
    assert "local/demo" in message and "no object of the database ladle.yaml was seen: ladle (marker 7)" in message
    # the twin's four markers, and possibly a rare false detection of an id nobody uses
    assert re.search(r"marker ids seen in the episode \(DICT_4X4_50\): 0, 1, 2, 3(, \d+)*$", message)
    assert "\n" not in message


def test_required_object_never_seen(demo_dataset):
    twin = load_objects(TWIN_OBJECTS).to_dict()
    twin["objects"].append({"id": "bowl", "class": "container", "shape": "open_box",
                            "dimensions": {"inner_length": 0.1, "inner_width": 0.1, "inner_height": 0.05, "wall": 0.004},
                            "mass": 0.2, "markers": [{"id": 9, "size": 0.04, "position": [0, 0, 0],
                                                      "quaternion_xyzw": [0, 0, 0, 1]}], "states": ["empty"]})
    db = parse_objects(twin)
    with pytest.raises(PerceptionError, match=r"required objects of the database .* never seen: bowl \(marker 9\)"
                                              r".*seen in the episode .*: 0, 1, 2, 3(, \d+)*$"):
        track_episode(demo_dataset, db.select(["target", "bowl"]), required=["bowl"])


def _edit_json(path, edit):
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_no_depth_or_no_rgb(tmp_path, demo_dataset):
    db = load_objects(TWIN_OBJECTS)
    no_depth = shallow_copy(demo_dataset, tmp_path / "no_depth")
    _edit_json(no_depth / "meta" / "info.json", lambda d: d["features"].pop("observation.depth.kinect"))
    with pytest.raises(PerceptionError, match=r"has no depth feature \(observation.depth.<camera>; it has .*"
                                              r"observation.images.kinect.*\): perception needs RGB-D"):
        track_episode(no_depth, db)
    no_rgb = shallow_copy(demo_dataset, tmp_path / "no_rgb")
    _edit_json(no_rgb / "meta" / "info.json", lambda d: d["features"].pop("observation.images.kinect"))
    with pytest.raises(PerceptionError, match=r"has no RGB feature \(observation.images.<camera>"):
        track_episode(no_rgb, db)
    with pytest.raises(DatasetError, match="not a LeRobot dataset"):  # the dataset reader's error, not perception's
        track_episode(tmp_path, db)
    assert not (tmp_path / "meta").exists()  # refused before LeRobot could fall back to the hub and leave meta/ behind
    with pytest.raises(DatasetError, match=r"no episode 3 \(episodes: 0\.\.0\)"):
        track_episode(demo_dataset, db, episode=3)


def test_no_intrinsics_or_extrinsics(tmp_path, demo_dataset):
    db = load_objects(TWIN_OBJECTS)
    no_ext = shallow_copy(demo_dataset, tmp_path / "no_ext")
    _edit_json(no_ext / "meta" / "conversion.json", lambda d: d["cameras"]["kinect"].pop("extrinsics"))
    with pytest.raises(PerceptionError, match=r"camera 'kinect' has no extrinsics \(its optical frame "
                                              r"'camera_rgb_optical_frame' was not in /tf_static"):
        track_episode(no_ext, db)
    no_cams = shallow_copy(demo_dataset, tmp_path / "no_cams")
    _edit_json(no_cams / "meta" / "conversion.json", lambda d: d.pop("cameras"))
    with pytest.raises(PerceptionError, match=r"no camera intrinsics \(no 'cameras' entry\)"):
        track_episode(no_cams, db)
    no_file = shallow_copy(demo_dataset, tmp_path / "no_file")
    (no_file / "meta" / "conversion.json").unlink()
    with pytest.raises(PerceptionError, match="conversion.json: missing"):
        track_episode(no_file, db)
