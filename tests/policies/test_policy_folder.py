"""The policy folder's schema (`policy_folder.py`): light to import, names equal to LeRobot's, a learned folder read
and written back through it, and the Q-table artefact (round trip, tampering, a table that does not fit refused)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from oneshot_lerobot.errors import OutputExistsError
from oneshot_lerobot.policies.oneshot import policy_folder as pf
from oneshot_lerobot.policies.oneshot.policy_folder import (
    PolicyFolderError,
    QTableArtefact,
    QTableIntegrityError,
    QTableMismatchError,
    QTableVariable,
    RolloutSource,
)
from oneshot_lerobot.skills.spec import SCOOP_OFFSET_LIMIT, SCOOP_WAYPOINTS, SkillSequence, SkillSpec
from tests.conftest import REPO_ROOT
from tests.policies import learned_policy_folder

PITCH_CHOICES = (-0.1, 0.0, 0.1)  # rad, the bounded actions of a self-evaluation table


@pytest.fixture(scope="module")
def learned(tmp_path_factory) -> Path:
    return learned_policy_folder(tmp_path_factory)


def test_importing_the_schema_loads_no_torch_lerobot_or_hub():
    code = ("import sys\n"
            "import oneshot_lerobot.policies.oneshot.policy_folder as pf\n"
            "print(sorted(m for m in ('torch', 'lerobot', 'huggingface_hub', 'mujoco') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "[]"


def test_names_are_lerobots_and_the_hubs():
    from huggingface_hub.constants import CONFIG_NAME, SAFETENSORS_SINGLE_FILE
    from lerobot.utils.constants import POLICY_POSTPROCESSOR_DEFAULT_NAME, POLICY_PREPROCESSOR_DEFAULT_NAME

    from oneshot_lerobot.policies.oneshot.configuration_oneshot import FORMAT_VERSION

    assert (pf.CONFIG_FILE, pf.WEIGHTS_FILE) == (CONFIG_NAME, SAFETENSORS_SINGLE_FILE)
    assert (pf.PREPROCESSOR_NAME, pf.POSTPROCESSOR_NAME) == (POLICY_PREPROCESSOR_DEFAULT_NAME,
                                                              POLICY_POSTPROCESSOR_DEFAULT_NAME)
    assert FORMAT_VERSION == pf.FORMAT_VERSION


def test_a_learned_folder_round_trips_through_the_schema(learned, tmp_path):
    sequence = pf.read_skill_sequence(learned)
    assert sequence.names == pf.skill_names(learned) == [s["skill"] for s in pf.check_policy_folder(learned)["skills"]]
    assert pf.policy_mode(learned) == "skills" and pf.read_policy_config(learned)["type"] == "oneshot"
    files = pf.read_runtime_files(learned)
    assert set(pf.tracked_objects(files.tracked)) >= {s.reference_object for s in sequence.skills}
    assert pf.demo_tool_poses(learned).shape == (len(files.tracked[pf.TOOL_KEY]), pf.POSE_WIDTH)
    # what learn wrote is what the typed sequence writes: the file is the SkillSequence's JSON
    assert json.loads((learned / pf.SKILL_SEQUENCE_FILE).read_text()) == sequence.to_json()
    copy = tmp_path / "copy"
    copy.mkdir()
    pf.copy_policy_files(learned, copy)
    for name in ("config.json", "model.safetensors"):
        shutil.copy(learned / name, copy / name)
    assert sorted(pf.folder_entries(copy)) == sorted(pf.folder_entries(learned))
    pf.write_skill_sequence(copy, sequence)
    pf.write_camera(copy, files.camera)
    pf.write_tracked_poses(copy, files.tracked[pf.TOOL_KEY], pf.tracked_objects(files.tracked))
    assert pf.read_skill_sequence(copy) == sequence and pf.read_camera(copy) == files.camera
    again = pf.read_runtime_files(copy).tracked
    assert all(np.array_equal(again[k], files.tracked[k], equal_nan=True) for k in again)
    pf.check_policy_folder(copy)
    # a sequence written before tunables existed still loads, with the defaults
    old = json.loads((learned / pf.SKILL_SEQUENCE_FILE).read_text())
    for entry in old["skills"]:
        entry.pop("tunables", None)
    (copy / pf.SKILL_SEQUENCE_FILE).write_text(json.dumps(old))
    assert pf.read_skill_sequence(copy) == sequence


def test_the_runtime_and_the_policy_read_the_same_specs(learned):
    from oneshot_lerobot.policies.oneshot import OneShotPolicy
    from oneshot_lerobot.skills.runtime import SkillRuntime

    runtime = SkillRuntime.from_folder(learned)
    sequence = pf.read_skill_sequence(learned)
    assert runtime.sequence == sequence and [s.spec for s in runtime.skills] == list(sequence.skills)
    policy = OneShotPolicy.from_pretrained(learned)
    assert policy.skill_sequence == json.loads((learned / pf.SKILL_SEQUENCE_FILE).read_text())


# ---------------------------------------------------------------------- Q-table artefacts
def _sequence() -> SkillSequence:
    path = [[0.01 * k, 0.0, 0.05, 0.0, 0.0, 0.0, 1.0] for k in range(9)]
    return SkillSequence((SkillSpec("approach", "source", relative_trajectory=np.array(path)),
                          SkillSpec("scoop", "source", relative_trajectory=np.array(path)),
                          SkillSpec("unscoop", "target", relative_trajectory=np.array(path))), fps=30.0)


def _scoop_table(**changes) -> QTableArtefact:
    """A self-evaluation table of the scoop's orientation offsets: state (waypoint, s* reached), action a pitch."""
    states = changes.pop("states", (QTableVariable("waypoint", "index", 0, SCOOP_WAYPOINTS - 1,
                                                   values=tuple(range(SCOOP_WAYPOINTS))),
                                    QTableVariable("goal_reached", "bool", 0, 1, values=(0, 1))))
    actions = changes.pop("actions", (QTableVariable("pitch_offset", "rad", -0.1, 0.1, values=PITCH_CHOICES),))
    shape = tuple(v.size for v in states) + tuple(v.size for v in actions)
    fields = dict(skill="scoop", skill_index=1, parameter="orientation_offsets", states=states, actions=actions,
                  table=np.arange(np.prod(shape), dtype=float).reshape(shape) / 7.0,
                  hyper_parameters={"alpha": 0.3, "gamma": 0.9, "epsilon": {"start": 1.0, "end": 0.05}},
                  seed=7, episodes=30, rollout_dataset=RolloutSource("local/selfeval", "/data/selfeval", range(30)))
    fields.update(changes)
    return QTableArtefact(**fields)


def test_qtable_round_trip(tmp_path):
    table = _scoop_table()
    path = table.save(tmp_path)
    assert path == tmp_path / "qtables" / "scoop-1-orientation_offsets.json"
    assert (tmp_path / "qtables" / "scoop-1-orientation_offsets.npz").is_file()
    meta = json.loads(path.read_text())
    assert meta["format"] == pf.QTABLE_FORMAT and meta["content_hash"] == table.content_hash()
    assert meta["rollout_dataset"]["episodes"] == list(range(30)) and meta["states"][0]["values"] == [0, 1, 2, 3, 4]
    assert meta["tool_version"].startswith("oneshot-lerobot ") and meta["created"]
    loaded = QTableArtefact.load(path)
    assert loaded.metadata() == table.metadata() and np.array_equal(loaded.table, table.table)
    assert QTableArtefact.load(path.with_suffix("")).content_hash() == table.content_hash()  # by name, no suffix
    loaded.check_against(_sequence().skills[1])
    assert [t.name for t in pf.load_qtables(tmp_path, _sequence())] == [table.name]
    with pytest.raises(OutputExistsError, match="Q-table exists"):
        table.save(tmp_path)
    table.with_table(table.table + 1.0).save(tmp_path, overwrite=True)
    assert np.array_equal(QTableArtefact.load(path).table, table.table + 1.0)


def test_a_tampered_qtable_fails_its_hash(tmp_path):
    path = _scoop_table().save(tmp_path)
    table_path = path.with_suffix(".npz")
    q = np.load(table_path)["q"].copy()
    q[2, 1, 0] += 1e-9
    np.savez(table_path, q=q)
    with pytest.raises(QTableIntegrityError, match="content hash") as err:
        QTableArtefact.load(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
    path2 = _scoop_table(name="second").save(tmp_path)
    meta = json.loads(path2.read_text())
    meta["seed"] = 8  # the metadata is covered too
    path2.write_text(json.dumps(meta))
    with pytest.raises(QTableIntegrityError, match="changed after it was written"):
        QTableArtefact.load(path2)


@pytest.mark.parametrize("changes, fragment", [
    (dict(skill_index=0), "the policy's skill 0 is 'approach', not 'scoop'"),
    (dict(skill_index=5), "tunes skill 5 \\('scoop'\\), the policy has 3 skills"),
    (dict(parameter="pour_pitch_offset"), "no tunable parameter 'pour_pitch_offset'.*orientation_offsets"),
    (dict(actions=(QTableVariable("pitch_offset", "deg", -5, 5, values=(-5.0, 5.0)),)), "in 'deg'"),
    (dict(actions=(QTableVariable("pitch_offset", "rad", -1.0, 1.0, values=(-1.0, 1.0)),)),
     f"exceed the parameter's \\[{-SCOOP_OFFSET_LIMIT}, {SCOOP_OFFSET_LIMIT}\\]"),
    (dict(states=(QTableVariable("waypoint", "index", 0, 3, values=(0, 1, 2, 3)),)), "has 4 values.*5 waypoints"),
    (dict(states=(QTableVariable("goal_reached", "bool", 0, 1, values=(0, 1)),)), "no 'waypoint' state"),
    (dict(actions=(QTableVariable("a", "rad", -0.1, 0.1, bins=3), QTableVariable("b", "rad", -0.1, 0.1, bins=3))),
     "2 action dims.*5 value"),
])
def test_a_qtable_that_does_not_fit_the_policy_is_refused_with_one_line(tmp_path, changes, fragment):
    path = _scoop_table(**changes).save(tmp_path)
    loaded = QTableArtefact.load(path)  # a well-formed table: it loads, it just belongs elsewhere
    with pytest.raises(QTableMismatchError, match=fragment) as err:
        loaded.check_against_sequence(_sequence())
    assert "\n" not in str(err.value) and loaded.name in str(err.value)
    assert isinstance(err.value, PolicyFolderError)


def test_malformed_tables_are_refused_when_built():
    with pytest.raises(PolicyFolderError, match="table shape"):
        _scoop_table(table=np.zeros((5, 2, 4)))
    with pytest.raises(PolicyFolderError, match="within"):
        QTableVariable("pitch", "rad", -0.1, 0.1, values=(0.0, 0.2))
    with pytest.raises(PolicyFolderError, match="repo id or a root"):
        RolloutSource(None, None, ())
    with pytest.raises(PolicyFolderError, match="name"):
        _scoop_table(name="../escape")


def test_the_policy_refuses_a_folder_with_a_qtable_that_does_not_fit(learned, tmp_path):
    from oneshot_lerobot.policies.oneshot import OneShotPolicy

    folder = tmp_path / "policy"
    shutil.copytree(learned, folder)
    sequence = pf.read_skill_sequence(folder)
    scoop = sequence.names.index("scoop")
    fits = _scoop_table(skill_index=scoop, rollout_dataset=RolloutSource(None, str(tmp_path / "rollouts"), (0, 1)))
    fits.save(folder)
    assert len(OneShotPolicy.from_pretrained(folder).skill_sequence["skills"]) == len(sequence)
    _scoop_table(skill_index=scoop, name="wrong", parameter="pour_pitch_offset").save(folder)
    with pytest.raises(QTableMismatchError, match="wrong.*no tunable parameter 'pour_pitch_offset'") as err:
        OneShotPolicy.from_pretrained(folder)
    assert "\n" not in str(err.value)
