"""Features, PIKs and segments on synthetic trajectories with known contacts; the skill classifier."""

import numpy as np
import pandas as pd
import pytest

from oneshot_lerobot.pik.classifier import TABLE_PATH, SkillClassifier, expand_rules, insert_transitions
from oneshot_lerobot.pik.features import ContainerGeometry, compute_features
from oneshot_lerobot.pik.infer import NoContactError, boundary_errors, frame_f1, infer_skills
from oneshot_lerobot.pik.keypoints import debounce, find_keypoints

FPS = 30.0
GEO = {"source": ContainerGeometry("source", (0.13, 0.10, 0.06)), "target": ContainerGeometry("target", (0.13, 0.10, 0.06))}
SOURCE = np.array([0.0, 0.13, 0.006, 0, 0, 0, 1.0])
TARGET = np.array([0.0, -0.13, 0.006, 0, 0, 0, 1.0])


def _min_jerk(a, b, n):
    s = np.linspace(0, 1, n)
    s = s**3 * (10 - 15 * s + 6 * s * s)
    return a + (b - a) * s[:, None]


def _quat_pitch(p):
    return np.array([0.0, np.sin(p / 2), 0.0, np.cos(p / 2)])


def scoop_demo(flicker_at: int | None = None):
    """A scripted demo: approach the source, dip in, lift, carry to the target, pour. Returns tool poses and the
    true boundaries (frames)."""
    keys = [  # position, pitch, frames
        (np.array([-0.12, 0.0, 0.22]), 0.0, 0),
        (np.array([-0.03, 0.13, 0.09]), 0.5, 45),   # approach
        (np.array([0.00, 0.13, 0.03]), 0.5, 25),    # scoop: in
        (np.array([0.03, 0.13, 0.03]), -0.2, 30),   # scoop: drag
        (np.array([0.03, 0.13, 0.16]), -0.1, 28),   # lift
        (np.array([0.0, -0.13, 0.16]), -0.1, 42),   # carry
        (np.array([0.0, -0.13, 0.16]), 1.2, 25),    # pour
        (np.array([0.0, -0.13, 0.16]), 1.2, 20),
    ]
    pos, pitch = [keys[0][0][None]], [np.array([keys[0][1]])]
    for (p0, a0, _), (p1, a1, n) in zip(keys[:-1], keys[1:]):
        pos.append(_min_jerk(p0, p1, n))
        pitch.append(np.linspace(a0, a1, n))
    pos = np.concatenate(pos)
    pitch = np.concatenate(pitch)
    tool = np.concatenate([pos, np.stack([_quat_pitch(p) for p in pitch])], axis=1)
    if flicker_at is not None:
        tool[flicker_at : flicker_at + 2, 2] = 0.03  # two frames of tracking noise dipping into the target
    sizes = [45, 55, 28, 42, 45]
    truth = np.cumsum([1] + sizes)[:-1].tolist()
    return tool, truth[1:]


def containers(n):
    return {"source": np.tile(SOURCE, (n, 1)), "target": np.tile(TARGET, (n, 1))}


def test_contact_feature_follows_the_geometry():
    tool, _ = scoop_demo()
    f = compute_features(tool, containers(len(tool)), GEO, FPS)
    # inside the inner footprint (+1 cm margin) and below the rim (-5 mm): the rule features.py states
    inside = (np.abs(tool[:, 0] - SOURCE[0]) <= 0.075) & (np.abs(tool[:, 1] - SOURCE[1]) <= 0.06) & (
        tool[:, 2] - SOURCE[2] <= 0.06 - 0.005)
    assert np.array_equal(f.psi.astype(bool), inside)
    assert set(np.unique(f.contact_object[f.psi == 1])) == {0}  # only the source is ever touched
    assert (f.phi == 1).all()


def test_keypoints_and_segments_on_a_known_trajectory():
    tool, truth = scoop_demo()
    inf = infer_skills(tool, containers(len(tool)), GEO, FPS)
    assert inf.skills == ["approach", "scoop", "retract", "transport", "unscoop"]
    errors = boundary_errors([s.start for s in inf.segments[1:]], truth)
    assert max(errors) <= 3, errors
    kinds = [k.kind for k in inf.keypoints]
    assert kinds == ["contact_on", "contact_off", "leave_object", "pour"]


def test_a_flicker_is_not_a_keypoint():
    tool, _ = scoop_demo(flicker_at=180)  # while carrying: 2 frames look like contact with the target
    f = compute_features(tool, containers(len(tool)), GEO, FPS)
    assert f.psi[180:182].all()  # the raw feature does flicker
    kps, _ = find_keypoints(f)
    assert [k.kind for k in kps] == ["contact_on", "contact_off", "leave_object", "pour"]


def test_debounce():
    s = np.array([0, 0, 0, 1, 1, 0, 0, 0, 1, 1, 1, 1, 1, 0])
    assert debounce(s, 3).tolist() == [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0]


def test_no_contact_is_a_clear_error():
    tool, _ = scoop_demo()
    tool[:, 2] = 0.3  # the tool never goes down into anything
    with pytest.raises(NoContactError, match="never enters a container"):
        infer_skills(tool, containers(len(tool)), GEO, FPS)


def test_shipped_training_table_is_the_rules():
    shipped = pd.read_csv(TABLE_PATH)
    generated = pd.DataFrame(expand_rules())
    pd.testing.assert_frame_equal(shipped.astype(str), generated.astype(str))


def test_classifier_cross_validates_and_generalizes_to_held_out_rows():
    from sklearn.model_selection import train_test_split
    from sklearn.tree import DecisionTreeClassifier

    from oneshot_lerobot.pik.classifier import encode

    clf = SkillClassifier.train()
    assert clf.cv_accuracy > 0.9
    rows = expand_rules()
    x = np.array([encode(r) for r in rows])
    y = np.array([r["skill"] for r in rows])
    xa, xb, ya, yb = train_test_split(x, y, test_size=0.25, random_state=1, stratify=y)
    held_out = DecisionTreeClassifier(random_state=0).fit(xa, ya).score(xb, yb)
    assert held_out > 0.85
    # the demo's segments, as features, get the paper's skills
    demo = [
        ({"phi": 1, "psi": 0, "u_dx": 0, "u_dy": 0, "filled_start": 0, "state_change": 0, "previous": "none"}, "approach"),
        ({"phi": 1, "psi": 1, "u_dx": 0, "u_dy": 0, "filled_start": 0, "state_change": 1, "previous": "approach"}, "scoop"),
        ({"phi": 1, "psi": 0, "u_dx": 1, "u_dy": 1, "filled_start": 1, "state_change": 0, "previous": "scoop"}, "retract"),
        ({"phi": 1, "psi": 0, "u_dx": 0, "u_dy": 0, "filled_start": 1, "state_change": 0, "previous": "retract"}, "transport"),
        ({"phi": 1, "psi": 0, "u_dx": 0, "u_dy": 0, "filled_start": 1, "state_change": 1, "previous": "transport"}, "unscoop"),
    ]
    for feats, skill in demo:
        assert clf.predict({**feats, "object_class": "container"}) == skill


def test_classifier_round_trip(tmp_path):
    clf = SkillClassifier.train()
    clf.save(tmp_path / "c.joblib")
    again = SkillClassifier.load(tmp_path / "c.joblib")
    row = {"phi": 1, "psi": 1, "u_dx": 0, "u_dy": 0, "filled_start": 0, "state_change": 1, "previous": "approach",
           "object_class": "container"}
    assert again.predict(row) == clf.predict(row) == "scoop"


def test_transition_skills_are_inserted_where_needed():
    assert insert_transitions(["approach", "scoop", "retract", "transport", "unscoop"]) == [
        ("approach", False), ("scoop", False), ("retract", False), ("transport", False), ("unscoop", False)]
    assert insert_transitions(["scoop", "transport"]) == [("scoop", False), ("retract", True), ("transport", False)]


def test_frame_f1():
    assert frame_f1(["a", "a", "b"], ["a", "a", "b"]) == 1.0
    assert frame_f1(["a", "b", "b"], ["a", "a", "b"]) == pytest.approx((2 / 3 + 2 / 3) / 2)
