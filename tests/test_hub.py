"""`oneshot push` / `oneshot pull` against a loopback hub (tests/hub_server.py): the real huggingface_hub and LeRobot
code speaks HTTP to 127.0.0.1; nothing here reaches the internet (in-process, a resolver guard refuses any other host).

In-process tests point the already imported client at the loopback hub (huggingface_hub reads HF_ENDPOINT and
HF_HUB_OFFLINE once, at import: `constants.ENDPOINT`, the resolve-URL template (also imported by name into
`file_download`), the module-level `HfApi` that `upload_file` is bound to, and the offline switch are patched); CLI tests run `python -m oneshot_lerobot.cli` with
HF_ENDPOINT / HF_HOME / HF_TOKEN in the environment.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT
from tests.hub_server import READ_TOKEN, WRITE_TOKEN, LoopbackHub

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
LEROBOT_SKIPS = ("images/",)  # what LeRobotDataset.push_to_hub leaves out of a dataset's upload


# ---------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def server():
    with LoopbackHub() as hub:
        yield hub


@pytest.fixture
def hub(server, tmp_path, monkeypatch):
    """The client pointed at the loopback hub: a write token in HF_TOKEN, an HF_HOME of its own (cache, stored
    token, hub records), online; any host but 127.0.0.1 refused by the resolver."""
    from huggingface_hub import constants, file_download, hf_api
    from huggingface_hub.utils import reset_sessions

    home = tmp_path / "hf_home"
    template = server.url + "/{repo_id}/resolve/{revision}/{filename}"
    monkeypatch.setattr(file_download, "HUGGINGFACE_CO_URL_TEMPLATE", template)  # imported by name there
    patches = {"ENDPOINT": server.url, "HUGGINGFACE_CO_URL_TEMPLATE": template, "HF_HUB_OFFLINE": False, "HF_HOME": str(home), "HF_HUB_CACHE": str(home / "hub"),
               "HF_TOKEN_PATH": str(home / "token"), "HF_STORED_TOKENS_PATH": str(home / "stored_tokens")}
    for name, value in patches.items():
        monkeypatch.setattr(constants, name, value)
    monkeypatch.setattr(hf_api.api, "endpoint", server.url)  # `upload_file` & co. are bound to this instance
    for name, value in {"HF_ENDPOINT": server.url, "HF_HOME": str(home), "HF_TOKEN": WRITE_TOKEN,
                        "HF_HUB_OFFLINE": "0", "HF_HUB_DISABLE_TELEMETRY": "1"}.items():
        monkeypatch.setenv(name, value)
    real = socket.getaddrinfo

    def loopback_only(host, *args, **kwargs):
        if host not in ("127.0.0.1", "localhost"):
            raise OSError(f"test_hub: refused to resolve {host}: tests reach nothing but the loopback hub")
        return real(host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", loopback_only)
    reset_sessions()
    server.cut("lfs", 0)
    server.cut("commit", 0)
    yield server
    reset_sessions()


@pytest.fixture(scope="module")
def learned(tmp_path_factory) -> Path:
    from tests.policies import learned_policy_folder

    return learned_policy_folder(tmp_path_factory)


@pytest.fixture(scope="module")
def dataset(learned) -> Path:
    return learned.parent / "dataset"  # the converted demonstration the policy was learned from


def tree(root: Path, skip: tuple[str, ...] = ()) -> dict[str, str]:
    """relative path -> sha256 of every file under `root` (not huggingface_hub's .cache/, not under `skip`)."""
    out = {}
    for path in sorted(Path(root).rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.is_file() and not rel.startswith(".cache/") and not rel.startswith(skip):
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def hashes(files: dict[str, bytes]) -> dict[str, str]:
    return {p: hashlib.sha256(b).hexdigest() for p, b in files.items() if p != ".gitattributes"}


def copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def tuned_folder(learned: Path, out: Path, parent: Path) -> Path:
    """A self-evaluated policy made cheaply: the learned folder plus a real Q-table artefact for its scoop, a
    self-evaluation report naming `parent`, and a trial dataset (a copy of a LeRobot dataset) in selfeval/rollouts."""
    import numpy as np

    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    copy(learned, out)
    sequence = pf.read_skill_sequence(out)
    index = sequence.names.index("scoop")
    k = sequence.skills[index].tunable_size("orientation_offsets")
    actions = (-0.1, 0.0, 0.1)
    table = pf.QTableArtefact(
        skill="scoop", skill_index=index, parameter="orientation_offsets",
        states=(pf.QTableVariable("waypoint", "index", 0, k - 1, values=tuple(range(k))),),
        actions=(pf.QTableVariable("pitch_change", "rad", -0.35, 0.35, values=actions),),
        table=np.arange(k * len(actions), dtype=float).reshape(k, len(actions)), hyper_parameters={"alpha": 0.2},
        seed=0, episodes=4, rollout_dataset=pf.RolloutSource(None, str(out / "selfeval" / "rollouts"), range(4)),
        name="scoop_container")
    table.save(out)
    report = {"format": "oneshot-lerobot self-evaluation v1", "policy": str(parent), "out": str(out), "trials": 4,
              "bootstrap": "rft", "seed": 0, "goal_kg": 0.0123, "greedy_offsets": [0.0] * k,
              "summary": {"first_reached": "0/4", "last_reached": "2/4"}, "qtable": "scoop_container"}
    (out / pf.SELFEVAL_REPORT_FILE).write_text(json.dumps(report))
    shutil.copytree(learned.parent / "dataset", out / "selfeval" / "rollouts")
    return out


# ---------------------------------------------------------------------------------------------- round trips
def test_dataset_round_trip_and_versions(hub, dataset, tmp_path):
    """push -> pull is bit-identical for every file the push sent; the card carries the provenance; LeRobot's v3.0
    tag and ours are set; a tag pulls its version, not the latest; the local dataset is not touched."""
    from oneshot_lerobot import hub as oh

    local = copy(dataset, tmp_path / "dataset")
    before = tree(local)
    result = oh.push(local, "ns/demo", tag="v1")
    assert tree(local) == before
    sent = hashes(hub.files("dataset", "ns/demo"))
    expected = {p: h for p, h in before.items() if not p.startswith(LEROBOT_SKIPS) and p != "README.md"}
    assert {p: h for p, h in sent.items() if p != "README.md"} == expected
    assert set(hub.repo("dataset", "ns/demo").tags) == {"v3.0", "v1"}
    assert hub.repo("dataset", "ns/demo").tags["v1"] == result.location.revision
    card = hub.files("dataset", "ns/demo")["README.md"].decode()
    assert "### Provenance" in card and "Converted from 1 rosbag(s)" in card and "ns/demo" in card
    assert oh.check_card_locally(card)["tags"][:2] == ["LeRobot", "oneshot-lerobot"]
    titles = [c.title for c in hub.repo("dataset", "ns/demo").commits.values()]
    assert titles[1:] == ["Upload dataset dataset (oneshot push)", "Upload dataset dataset (oneshot push): dataset card"]

    pulled = oh.pull("ns/demo", tmp_path / "pulled")
    assert tree(pulled.out) == sent and not (pulled.out / ".cache").exists()

    (local / "meta" / "recipe.yaml").write_text((local / "meta" / "recipe.yaml").read_text() + "# edited\n")
    second = oh.push(local, "ns/demo")
    assert second.location.revision != result.location.revision
    old = oh.pull("ns/demo", tmp_path / "old", revision="v1")
    new = oh.pull("ns/demo@main", tmp_path / "new")
    assert (old.out / "meta" / "recipe.yaml").read_bytes() == (dataset / "meta" / "recipe.yaml").read_bytes()
    assert (new.out / "meta" / "recipe.yaml").read_text().endswith("# edited\n")
    assert old.location.revision == result.location.revision

    from oneshot_lerobot.dataset_io.reading import open_metadata

    assert open_metadata(new.out).total_episodes == open_metadata(dataset).total_episodes
    same = oh.push(local, "ns/demo", revision="exp")  # a new branch from main, holding just that: no new commit
    repo = hub.repo("dataset", "ns/demo")
    assert same.unchanged and repo.branches["exp"] == repo.branches["main"] == second.location.revision


def test_policy_round_trip_loads_and_versions(hub, learned, tmp_path):
    """push -> pull gives the folder back bit for bit (plus its card); OneShotPolicy loads the pulled folder; a
    commit sha pulls that version, and a file the folder no longer has is gone from the next version."""
    from oneshot_lerobot import hub as oh
    from oneshot_lerobot.policies.oneshot import OneShotPolicy

    local = copy(learned, tmp_path / "policy")
    (local / "notes.txt").write_text("first version\n")
    before = tree(local)
    first = oh.push(local, "ns/scoop", message="first")
    assert tree(local) == before
    sent = hashes(hub.files("model", "ns/scoop"))
    assert {p: h for p, h in sent.items() if p != "README.md"} == before
    card = hub.files("model", "ns/scoop")["README.md"].decode()
    assert "## Skill sequence" in card and "| 1 | scoop |" in card and "## Lineage" in card
    assert f"`{learned.parent / 'dataset'}` (a local folder; not known on the hub)" in card
    meta = oh.check_card_locally(card)
    assert meta["library_name"] == "lerobot" and "oneshot" in meta["tags"] and "base_model" not in meta

    pulled = oh.pull("ns/scoop", tmp_path / "pulled")
    assert tree(pulled.out) == sent
    policy = OneShotPolicy.from_pretrained(pulled.out)
    assert policy.skill_sequence == json.loads((local / "skill_sequence.json").read_text())

    (local / "notes.txt").unlink()
    second = oh.push(local, "ns/scoop", revision="exp")
    assert "notes.txt" not in hub.files("model", "ns/scoop", "exp")
    assert "notes.txt" in hub.files("model", "ns/scoop", "main")  # the branch moved, main did not
    old = oh.pull("ns/scoop", tmp_path / "old", revision=first.location.revision)
    assert (old.out / "notes.txt").read_text() == "first version\n"
    assert second.branch == "exp" and second.location.revision == hub.repo("model", "ns/scoop").branches["exp"]


def test_lineage_eval_and_with_datasets(hub, learned, dataset, tmp_path):
    """A self-evaluated policy's card: the eval figures of the run beside it, the self-evaluation with its Q-table
    hashes, the parent and the demonstration by repo id and commit (both pushed before, so known), its trial
    dataset pushed beside it (--with-datasets) and linked."""
    from oneshot_lerobot import hub as oh

    demo = oh.push(dataset, "ns/demo-ds")
    parent = oh.push(learned, "ns/parent")
    tuned = tuned_folder(learned, tmp_path / "runs" / "tuned", parent=learned)
    run = tmp_path / "runs" / "eval_tuned"
    run.mkdir()
    info = {"aggregated": {"pc_success": 75.0, "n_episodes": 4, "median_transferred_g": 41.5},
            "oneshot": {"policy": str(tuned), "tool": "oneshot-lerobot test", "mode": "skills", "created_unix": 1.0e9,
                        "suite_description": "suite smoke"}}
    (run / "eval_info.json").write_text(json.dumps(info))
    result = oh.push(tuned, "ns/tuned", with_datasets=True, tag="v1")
    assert [c.location.repo_id for c in result.companions] == ["ns/tuned-selfeval-rollouts"]  # the demo is known
    rollouts = result.companions[0].location.revision
    assert hub.repo("dataset", "ns/tuned-selfeval-rollouts").tags["v1"] == rollouts
    card = hub.files("model", "ns/tuned")["README.md"].decode()
    meta = oh.check_card_locally(card)
    assert meta["base_model"] == "ns/parent" and set(meta["datasets"]) == {"ns/demo-ds", "ns/tuned-selfeval-rollouts"}
    assert f"[ns/parent](/ns/parent/tree/{parent.location.revision})" in card
    assert f"[ns/demo-ds](/datasets/ns/demo-ds/tree/{demo.location.revision})" in card
    assert f"/datasets/ns/tuned-selfeval-rollouts/tree/{rollouts}" in card
    assert "| success (%) | 75.0 |" in card and "eval_tuned/eval_info.json" in card
    qmeta = json.loads((tuned / "qtables" / "scoop_container.json").read_text())
    npz = hashlib.sha256((tuned / "qtables" / "scoop_container.npz").read_bytes()).hexdigest()
    assert qmeta["content_hash"] in card and npz in card and "**self-evaluation**" in card
    trial_card = hub.files("dataset", "ns/tuned-selfeval-rollouts")["README.md"].decode()
    assert "trial dataset of the policy `ns/tuned`" in trial_card
    assert "selfeval/rollouts/meta/info.json" in hub.files("model", "ns/tuned")  # the folder stays whole


# ---------------------------------------------------------------------------------------------- cut off
def test_a_commit_cut_off_leaves_no_half_version(hub, learned, tmp_path):
    from oneshot_lerobot import hub as oh

    local = copy(learned, tmp_path / "policy")
    before = tree(local)
    hub.cut("commit")
    with pytest.raises(oh.HubError, match="connection to .* failed"):
        oh.push(local, "ns/cut")
    repo = hub.repo("model", "ns/cut")
    assert list(hub.files("model", "ns/cut")) == [".gitattributes"] and len(repo.commits) == 1
    assert tree(local) == before
    result = oh.push(local, "ns/cut")
    assert {p: h for p, h in hashes(hub.files("model", "ns/cut")).items() if p != "README.md"} == before
    assert not result.unchanged


def test_an_lfs_upload_cut_off_leaves_no_half_version(hub, dataset, tmp_path, monkeypatch):
    """Every LFS upload dropped halfway (the client's retries shortened): the push fails with one line, the hub
    holds no commit of it; the next push succeeds."""
    import huggingface_hub.lfs
    from huggingface_hub.utils import http_backoff

    from oneshot_lerobot import hub as oh

    monkeypatch.setattr(huggingface_hub.lfs, "http_backoff",
                        functools.partial(http_backoff, max_retries=1, base_wait_time=0.01, max_wait_time=0.01))
    local = copy(dataset, tmp_path / "dataset")
    before = tree(local)
    hub.cut("lfs", times=1000)
    with pytest.raises(oh.HubError, match="connection to .* failed"):
        oh.push(local, "ns/cut-ds")
    assert list(hub.files("dataset", "ns/cut-ds")) == [".gitattributes"]
    assert len(hub.repo("dataset", "ns/cut-ds").commits) == 1 and not hub.repo("dataset", "ns/cut-ds").tags
    assert tree(local) == before
    hub.cut("lfs", 0)
    oh.push(local, "ns/cut-ds")
    assert "v3.0" in hub.repo("dataset", "ns/cut-ds").tags


# ---------------------------------------------------------------------------------------------- the rest in-process
def test_pull_is_whole_or_absent_and_refuses_an_existing_folder(hub, learned, tmp_path):
    from oneshot_lerobot import hub as oh
    from oneshot_lerobot.errors import OutputExistsError

    oh.push(learned, "ns/pull-me")
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    with pytest.raises(OutputExistsError, match="--overwrite"):
        oh.pull("ns/pull-me", out)
    assert (out / "mine.txt").read_text() == "keep"
    with pytest.raises(oh.HubError, match="no revision 'nope'"):
        oh.pull("ns/pull-me", tmp_path / "bad", revision="nope", overwrite=True)
    assert not (tmp_path / "bad").exists() and not list(tmp_path.glob(".bad.partial-*"))
    oh.pull("ns/pull-me", out, overwrite=True)
    assert not (out / "mine.txt").exists() and (out / "config.json").is_file()


def test_resolve_repo(hub, learned, dataset, tmp_path):
    """A local path as it is; a repo id (NS/NAME[@REV]) downloaded into the hub cache; anything else one line."""
    from oneshot_lerobot import hub as oh
    from oneshot_lerobot.dataset_io.reading import open_metadata
    from oneshot_lerobot.policies.oneshot import OneShotPolicy

    assert oh.resolve_repo(learned, "policy") == learned
    pushed = oh.push(learned, "ns/resolve-me", tag="v1")
    oh.push(dataset, "ns/resolve-ds")
    folder = oh.resolve_repo("ns/resolve-me@v1", "policy")
    assert folder.name == pushed.location.revision and str(folder).startswith(str(Path(os.environ["HF_HOME"])))
    assert OneShotPolicy.from_pretrained(folder).skill_sequence is not None
    assert oh.locate(folder) == oh.Location(str(folder), "model", "ns/resolve-me", pushed.location.revision)
    assert open_metadata(oh.resolve_repo("ns/resolve-ds", "dataset")).total_episodes >= 1
    with pytest.raises(oh.HubError, match="not a hub repo id"):
        oh.resolve_repo(tmp_path / "nothing", "policy")
    with pytest.raises(oh.HubError, match="no dataset repo ns/absent"):
        oh.resolve_repo("ns/absent", "dataset")


def test_card_validation_uses_the_hub_only_where_it_is_the_official_one(hub, monkeypatch):
    """huggingface_hub 0.35's RepoCard.validate posts to huggingface.co whatever HF_ENDPOINT says: it is called for
    the official endpoint only; elsewhere the YAML metadata is checked here."""
    from huggingface_hub import ModelCard, constants

    from oneshot_lerobot import hub as oh

    calls = []
    monkeypatch.setattr(ModelCard, "validate", lambda self, repo_type=None: calls.append(repo_type))
    good = ModelCard("---\nlicense: apache-2.0\ntags:\n- robotics\n---\n\n# hi\n")
    oh.validate_card(good, "model")
    assert calls == []
    monkeypatch.setattr(constants, "ENDPOINT", oh.OFFICIAL_ENDPOINT)
    oh.validate_card(good, "model")
    assert calls == ["model"]
    for text, fragment in (("# no metadata\n", "no YAML metadata"), ("---\ntags: robotics\n---\n", "list of strings"),
                           ("---\n[a, b]\n---\n", "not a mapping"), ("---\nlicense: [1]\n---\n", "must be a string")):
        with pytest.raises(oh.HubError, match=fragment):
            oh.check_card_locally(text)


def test_neither_dataset_nor_policy_is_refused(tmp_path):
    from oneshot_lerobot import hub as oh

    with pytest.raises(oh.HubError, match="neither a dataset"):
        oh.artefact_kind(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"type": "act"}))
    with pytest.raises(oh.HubError, match="not a one-shot policy"):
        oh.artefact_kind(tmp_path)
    assert oh.parse_repo_ref("ns/name@v1.0") == ("ns/name", "v1.0") and oh.parse_repo_ref("./ns/name") is None


# ---------------------------------------------------------------------------------------------- the CLI
def cli_env(hub: LoopbackHub, home: Path, **extra: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("HF_", "HUGGING"))}
    env.update(MUJOCO_GL="egl", HF_ENDPOINT=hub.url, HF_HOME=str(home), HF_HUB_DISABLE_TELEMETRY="1",
               HF_TOKEN=WRITE_TOKEN)
    for key, value in extra.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env


def oneshot(env: dict, *args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*ONESHOT, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT, env=env)


def one_line_exit_2(proc: subprocess.CompletedProcess, fragment: str) -> str:
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert fragment in lines[0], lines[0]
    assert WRITE_TOKEN not in proc.stdout + proc.stderr and "bad-token-1234" not in proc.stdout + proc.stderr
    return lines[0]


def test_cli_errors_are_one_line_exit_2(hub, learned, tmp_path):
    """A refused token, no token, an unknown repo, a revision that does not exist, a private repo without a token,
    HF_HUB_OFFLINE=1 with nothing cached, a PATH that is neither dataset nor policy: one line, exit 2."""
    home = tmp_path / "home"
    from oneshot_lerobot import hub as oh

    oh.push(learned, "ns/errors")
    oh.push(learned, "ns/secret", private=True)
    out = str(tmp_path / "out")
    line = one_line_exit_2(oneshot(cli_env(hub, home, HF_TOKEN="bad-token-1234"), "push", str(learned), "--repo-id",
                                   "ns/refused", "--quiet"), "refused the token (401)")
    assert line.startswith("oneshot push: error: push ")
    one_line_exit_2(oneshot(cli_env(hub, home, HF_TOKEN=None), "push", str(learned), "--repo-id", "ns/anon",
                            "--quiet"), "none was found")
    one_line_exit_2(oneshot(cli_env(hub, home, HF_TOKEN=READ_TOKEN), "push", str(learned), "--repo-id", "ns/ro",
                            "--quiet"), "403")
    one_line_exit_2(oneshot(cli_env(hub, home), "pull", "ns/nobody", "--out", out), "no repo ns/nobody")
    one_line_exit_2(oneshot(cli_env(hub, home), "pull", "ns/errors", "--revision", "v9", "--out", out),
                    "has no revision 'v9'")
    one_line_exit_2(oneshot(cli_env(hub, home, HF_TOKEN=None), "pull", "ns/secret", "--repo-type", "model", "--out",
                            out), "private repo needs a token")
    one_line_exit_2(oneshot(cli_env(hub, home, HF_HUB_OFFLINE="1"), "pull", "ns/errors", "--out", out),
                    "HF_HUB_OFFLINE=1")
    one_line_exit_2(oneshot(cli_env(hub, home, HF_HUB_OFFLINE="1"), "push", str(learned), "--repo-id", "ns/off"),
                    "HF_HUB_OFFLINE=1 forbids")
    one_line_exit_2(oneshot(cli_env(hub, home), "push", str(tmp_path), "--repo-id", "ns/x"), "neither a dataset")
    one_line_exit_2(oneshot(cli_env(hub, home), "push", str(learned), "--repo-id", "not-a-repo-id"), "NAMESPACE/NAME")
    assert not Path(out).exists() and "ns/refused" not in str(hub.repos)
    for path in home.rglob("*"):
        if path.is_file():
            assert WRITE_TOKEN.encode() not in path.read_bytes(), path


def test_cli_push_pull_with_a_stored_login_and_eval_by_repo_id(hub, learned, tmp_path):
    """The token of `hf auth login` (HF_HOME/token, no HF_TOKEN); pull then offline from the cache; `oneshot eval
    --policy NS/NAME` fetches the repo and runs one smoke episode on it. No token in any output or file."""
    home = tmp_path / "home"
    home.mkdir()
    (home / "token").write_text(WRITE_TOKEN)
    env = cli_env(hub, home, HF_TOKEN=None)
    proc = oneshot(env, "push", str(learned), "--repo-id", "ns/cli", "--tag", "v1", "--quiet")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "pushed policy" in proc.stdout and "tag v1" in proc.stdout
    proc = oneshot(env, "push", str(learned), "--repo-id", "ns/cli", "--tag", "v1", "--quiet")
    one_line_exit_2(proc, "already has the tag 'v1'")
    proc = oneshot(env, "pull", "ns/cli@v1", "--out", str(tmp_path / "pulled"), "--quiet")
    assert proc.returncode == 0 and "a one-shot policy folder" in proc.stdout, proc.stderr[-3000:]
    assert {p: h for p, h in tree(tmp_path / "pulled").items() if p != "README.md"} == tree(learned)

    run = tmp_path / "run"
    proc = oneshot(env, "eval", "--policy", "ns/cli@v1", "--suite", "eval/smoke.yaml", "--episodes", "1", "--workers",
                   "1", "--videos", "0", "--no-rollouts", "--out", str(run), "--quiet", timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "fetched into the hub cache" in proc.stdout
    info = json.loads((run / "eval_info.json").read_text())
    assert "models--ns--cli" in info["oneshot"]["policy"]
    proc = oneshot(cli_env(hub, home, HF_TOKEN=None, HF_HUB_OFFLINE="1"), "pull", "ns/cli@v1", "--out",
                   str(tmp_path / "offline"), "--quiet")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert tree(tmp_path / "offline") == tree(tmp_path / "pulled")
    for path in [*home.rglob("*"), *run.rglob("*"), *(tmp_path / "pulled").rglob("*")]:
        if path.is_file() and path.name != "token":
            assert WRITE_TOKEN.encode() not in path.read_bytes(), path


def test_push_and_pull_are_not_offline_verbs_and_eval_and_learn_take_repo_ids():
    from oneshot_lerobot import cli

    assert not {"push", "pull"} & set(cli.OFFLINE_VERBS)
    assert cli.REPO_ARGS == {"eval": ("policy", "policy"), "learn": ("dataset", "dataset"),
                             "self-eval": ("policy", "policy"), "coach": ("policy", "policy"),
                             "replay": ("dataset", "dataset")}


def test_cli_replay_of_a_dataset_repo(hub, dataset, tmp_path):
    """`oneshot replay --dataset NS/NAME@REV` replays the hub cache's copy of that version."""
    from oneshot_lerobot import hub as oh

    oh.push(dataset, "ns/replay-me")
    out = tmp_path / "replay"
    proc = oneshot(cli_env(hub, tmp_path / "home"), "replay", "--dataset", "ns/replay-me@v3.0", "--out", str(out),
                   "--quiet", timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "fetched into the hub cache" in proc.stdout and "demonstration episode(s)" in proc.stdout
    report = json.loads((out / "replay_report.json").read_text())
    assert report["kind"] == "demo" and "hub" in report["dataset"]


def test_cli_learn_from_a_dataset_repo_names_it_in_the_lineage(hub, dataset, tmp_path):
    """`oneshot learn --dataset NS/NAME@v3.0` learns from the hub cache's copy; the policy it writes then names
    that repo and commit as its demonstration on its card, with no record needed."""
    from oneshot_lerobot import hub as oh

    pushed = oh.push(dataset, "ns/learn-from-me")
    out = tmp_path / "policy"
    proc = oneshot(cli_env(hub, tmp_path / "home"), "learn", "--dataset", "ns/learn-from-me@v3.0", "--out", str(out),
                   timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    card = oh.policy_card_text(out, "ns/learned")
    sha = pushed.location.revision
    assert f"demonstration dataset: [ns/learn-from-me](/datasets/ns/learn-from-me/tree/{sha})" in card
    assert oh.check_card_locally(card)["datasets"] == ["ns/learn-from-me"]


@pytest.mark.parametrize("meta_file, meta, fragments", [
    ("meta/eval.json", {"policy": "out/p", "mode": "skills", "tool": "t", "suite": {"name": "smoke"},
                        "episodes": [{"episode_index": 0, "seed": 7, "n_balls": 30, "transferred_g": 41.0,
                                      "spilled_g": 0.0, "success": True}]},
     ("`oneshot eval`): 1 episode(s)", "policy: `out/p` (mode `skills`)", "episode 0: seed 7")),
    ("meta/selfeval.json", {"policy": "out/p", "bootstrap": "rft", "seed": 3, "trials": [{}, {}]},
     ("`oneshot self-eval`): 2 episode(s)", "policy: `out/p`, bootstrap rft, seed 3")),
    ("meta/coach.json", {"policy": "out/q", "goal_kg": 0.025, "input": {"skill": "unscoop"}, "seed": 0, "trials": [{}]},
     ("`oneshot coach`): 1 episode(s)", "goal 25 g")),
    (None, None, ("no provenance recorded",)),
])
def test_dataset_cards_summarise_the_metadata_of_each_kind(dataset, tmp_path, meta_file, meta, fragments):
    """The card of a dataset as pushed: the provenance its writer recorded (rollouts, trials), or a note."""
    from oneshot_lerobot import hub as oh

    local = copy(dataset, tmp_path / "dataset")
    (local / "meta" / "conversion.json").unlink()
    if meta_file:
        (local / meta_file).write_text(json.dumps(meta))
    card = oh.dataset_card_text(local, "ns/kind", lines=["an extra line"])
    for fragment in (*fragments, "- an extra line", "ns/kind"):
        assert fragment in card
    oh.check_card_locally(card)


def test_lerobot_eval_runs_a_pushed_policy_by_repo_id(hub, learned, tmp_path):
    """LeRobot's own `lerobot-eval --policy.path=NS/NAME` downloads the pushed policy from the hub and runs it."""
    from oneshot_lerobot import hub as oh

    oh.push(learned, "ns/for-lerobot-eval")
    out = tmp_path / "eval"
    env = cli_env(hub, tmp_path / "home", HF_HUB_OFFLINE="0")
    cmd = [str(Path(sys.executable).with_name("lerobot-eval")), "--policy.path=ns/for-lerobot-eval",
           "--env.type=oneshot_scooping", "--env.discover_packages_path=oneshot_lerobot", "--env.episode_length=30",
           "--env.n_balls=20", "--eval.n_episodes=1", "--eval.batch_size=1", "--policy.device=cpu",
           f"--output_dir={out}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads((out / "eval_info.json").read_text())["overall"]["n_episodes"] == 1
    assert (tmp_path / "home" / "hub" / "models--ns--for-lerobot-eval").is_dir()
