"""A loopback Hugging Face hub for tests: the part of the hub's HTTP API that huggingface_hub 0.35 (and LeRobot
through it) calls to create, push, tag, list and download a repo, served by `http.server` on 127.0.0.1 in a thread.

Like the hub it checks `Authorization: Bearer <token>` (a wrong token is refused with 401 on every request, a push
without a write token too, a private repo reads as missing without a token), keeps every commit of every branch (a
tag or a commit sha downloads that version, not the latest), decides regular vs LFS per file at preupload, takes
LFS objects through the batch API and an upload URL on the same server (checked against their sha256) and applies a
commit only once its whole NDJSON body arrived and every LFS object it names is stored: a commit is whole or absent.

`cut(kind, times)` drops the connection of the next `times` LFS uploads (`"lfs"`) or commits (`"commit"`) halfway
through their body, as a network failure would. Blobs live in memory: test datasets are a few MB.

Served (TYPE is models or datasets; PREFIX is empty for models, `datasets/` for datasets):
  POST   /api/repos/create                              GET  /api/whoami-v2
  GET    /api/TYPE/NS/NAME[/revision/REV]               POST /api/validate-yaml
  GET    /api/TYPE/NS/NAME/refs                         GET  /api/TYPE/NS/NAME/commits/REV
  GET    /api/TYPE/NS/NAME/tree/REV[/PATH]?recursive=   POST /api/TYPE/NS/NAME/preupload/REV
  POST   /api/TYPE/NS/NAME/commit/REV  (NDJSON: header, file, lfsFile, deletedFile, deletedFolder)
  POST   /api/TYPE/NS/NAME/branch/NAME, DELETE same     POST /api/TYPE/NS/NAME/tag/REV, DELETE .../tag/TAG
  POST   /PREFIXNS/NAME.git/info/lfs/objects/batch      PUT  /lfs-upload/PREFIXNS/NAME/OID  (the batch's href)
  HEAD, GET /PREFIXNS/NAME/resolve/REV/PATH  (ETag, X-Repo-Commit, X-Linked-Etag, X-Linked-Size, Content-Length, Range)
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import json
import re
import socket
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote, urlsplit

WRITE_TOKEN = "hf_loopbackWriteTokenDoNotLeak0123456789"
READ_TOKEN = "hf_loopbackReadTokenDoNotLeak0123456789"
USER = "tester"
GITATTRIBUTES = b"*.safetensors filter=lfs diff=lfs merge=lfs -text\n*.parquet filter=lfs diff=lfs merge=lfs -text\n"
REGULAR_MAX_BYTES = 5 * 1024 * 1024  # above this the hub wants LFS; binary files go to LFS at any size
INVALID_TOKEN = "Invalid credentials in Authorization header"  # the hub's words: huggingface_hub keys on them
REPO = r"(?P<ns>[\w.-]+)/(?P<name>[\w.-]+)"
TYPE = r"(?P<type>models|datasets)"


def git_blob_oid(data: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


def lfs_pointer(sha256: str, size: int) -> bytes:
    return f"version https://git-lfs.github.com/spec/v1\noid sha256:{sha256}\nsize {size}\n".encode()


@dataclass(frozen=True)
class Entry:
    """One file of a commit: its content's sha256 (the key of the blob store), size, and whether it is LFS."""

    sha256: str
    size: int
    lfs: bool

    def oid(self, data: bytes) -> str:
        return git_blob_oid(lfs_pointer(self.sha256, self.size) if self.lfs else data)


@dataclass
class Commit:
    sha: str
    parent: str | None
    files: dict[str, Entry]
    title: str
    message: str
    date: str


@dataclass
class Repo:
    type: str  # "model" | "dataset"
    id: str
    private: bool
    commits: dict[str, Commit] = field(default_factory=dict)
    branches: dict[str, str] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)
    lfs: set[str] = field(default_factory=set)  # sha256 of the LFS objects uploaded to this repo (LFS storage is per repo)

    def resolve(self, revision: str) -> str | None:
        """A branch, a tag or a commit sha (or a prefix of 7+ hex digits) -> the commit sha."""
        if revision in self.branches:
            return self.branches[revision]
        if revision in self.tags:
            return self.tags[revision]
        if re.fullmatch(r"[0-9a-f]{7,40}", revision):
            found = [sha for sha in self.commits if sha.startswith(revision)]
            if len(found) == 1:
                return found[0]
        return None


class _Dropped(Exception):
    """The handler dropped the connection on purpose (a `cut`)."""


class HubError(Exception):
    def __init__(self, status: int, message: str, code: str | None = None, headers: dict | None = None,
                 body: dict | None = None):
        super().__init__(message)
        self.status, self.message, self.code, self.headers = status, message, code, headers or {}
        self.body = body or {}


class LoopbackHub:
    """The hub's state and the server; `url` is what HF_ENDPOINT should be. Use as a context manager."""

    def __init__(self) -> None:
        self.repos: dict[tuple[str, str], Repo] = {}
        self.blobs: dict[str, bytes] = {}  # sha256 -> content (regular files and LFS objects alike)
        self.tokens = {WRITE_TOKEN: "write", READ_TOKEN: "read"}
        self.cuts: dict[str, int] = {}
        self.requests: list[tuple[str, str]] = []  # (method, path) of every request, for the tests to read
        self.lock = threading.RLock()
        self._counter = 0
        self.server = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
        self.server.daemon_threads = True
        self.server.hub = self  # type: ignore[attr-defined]
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, name="loopback-hub", daemon=True)

    def __enter__(self) -> LoopbackHub:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.server.shutdown()
        self.server.server_close()

    # ------------------------------------------------------------------ for tests
    def cut(self, kind: str, times: int = 1) -> None:
        """Drop the connection of the next `times` requests of `kind` ("lfs" uploads or "commit"s) mid-body."""
        assert kind in ("lfs", "commit"), kind
        with self.lock:
            self.cuts[kind] = times

    def repo(self, repo_type: str, repo_id: str) -> Repo:
        return self.repos[(repo_type, repo_id)]

    def files(self, repo_type: str, repo_id: str, revision: str = "main") -> dict[str, bytes]:
        """path -> content of the repo at `revision`."""
        repo = self.repo(repo_type, repo_id)
        commit = repo.commits[repo.resolve(revision)]
        return {path: self.blobs[e.sha256] for path, e in commit.files.items()}

    # ------------------------------------------------------------------ state changes (under the lock)
    def _take_cut(self, kind: str) -> bool:
        with self.lock:
            left = self.cuts.get(kind, 0)
            if left:
                self.cuts[kind] = left - 1
            return bool(left)

    def _new_commit(self, repo: Repo, parent: str | None, files: dict[str, Entry], title: str, message: str) -> str:
        self._counter += 1
        listing = json.dumps(sorted((p, e.sha256) for p, e in files.items()))
        sha = hashlib.sha1(f"{repo.id}\n{parent}\n{listing}\n{title}\n{self._counter}".encode()).hexdigest()
        date = time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime())
        repo.commits[sha] = Commit(sha, parent, dict(files), title, message, date)
        return sha

    def create_repo(self, repo_type: str, repo_id: str, private: bool) -> Repo:
        repo = Repo(repo_type, repo_id, private)
        sha256 = hashlib.sha256(GITATTRIBUTES).hexdigest()
        self.blobs[sha256] = GITATTRIBUTES
        repo.branches["main"] = self._new_commit(repo, None, {".gitattributes": Entry(sha256, len(GITATTRIBUTES),
                                                                                          False)},
                                                 "initial commit", "")
        self.repos[(repo_type, repo_id)] = repo
        return repo


def _type_of(segment: str) -> str:
    return "dataset" if segment in ("datasets", "datasets/") else "model"


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server_version = "LoopbackHub/1"

    def log_message(self, format, *args) -> None:  # quiet: pytest shows failures, not every request
        pass

    @property
    def hub(self) -> LoopbackHub:
        return self.server.hub  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ plumbing
    def do_GET(self) -> None:
        self._dispatch("GET")

    def do_HEAD(self) -> None:
        self._dispatch("HEAD")

    def do_POST(self) -> None:
        self._dispatch("POST")

    def do_PUT(self) -> None:
        self._dispatch("PUT")

    def do_DELETE(self) -> None:
        self._dispatch("DELETE")

    def finish(self) -> None:
        with contextlib.suppress(OSError):
            super().finish()

    def _body(self, limit: int | None = None) -> bytes:
        if self.body_read:
            return b""
        self.body_read = True
        length = int(self.headers.get("Content-Length") or 0)
        return self.rfile.read(length if limit is None else min(limit, length))

    def _drop(self) -> None:
        """Read half the body, then close the connection without an answer."""
        self._body(limit=int(self.headers.get("Content-Length") or 0) // 2)
        self.close_connection = True
        with contextlib.suppress(OSError):
            self.connection.shutdown(socket.SHUT_RDWR)
        raise _Dropped

    def _send(self, status: int, body: bytes | dict | list = b"", headers: dict | None = None,
              content_type: str = "application/json") -> None:
        data = json.dumps(body).encode() if isinstance(body, (dict, list)) else body
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        for key, value in (headers or {}).items():
            self.send_header(key, str(value))
        if "Content-Length" not in (headers or {}):
            self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(data)

    def _dispatch(self, method: str) -> None:
        split = urlsplit(self.path)
        path, query = split.path, parse_qs(split.query)
        with self.hub.lock:
            self.hub.requests.append((method, path))
        self.body_read = False
        try:
            self.role = self._authenticate()
            for verb, pattern, handler in ROUTES:
                match = re.fullmatch(pattern, path)
                if verb == method or (verb == "GET" and method == "HEAD" and handler is _Handler.resolve):
                    if match:
                        return handler(self, query=query, **match.groupdict())
            raise HubError(404, f"no route {method} {path}")
        except _Dropped:
            return
        except HubError as err:
            headers = dict(err.headers)
            headers["X-Error-Message"] = err.message
            if err.code:
                headers["X-Error-Code"] = err.code
            with contextlib.suppress(OSError):
                self._body()  # drain what the client sent (if not read yet), so the connection stays usable
            self._send(err.status, {"error": err.message, **err.body}, headers)

    def _authenticate(self) -> str | None:
        header = self.headers.get("Authorization")
        if not header:
            return None
        token = header.removeprefix("Bearer ").strip()
        role = self.hub.tokens.get(token)
        if role is None:
            raise HubError(401, INVALID_TOKEN)
        return role

    def _need_write(self) -> None:
        if self.role is None:
            raise HubError(401, "You must be authenticated to write to the hub (no token was sent)")
        if self.role != "write":
            raise HubError(403, "This token has read access only")

    def _repo(self, type: str, ns: str, name: str) -> Repo:
        repo = self.hub.repos.get((_type_of(type), f"{ns}/{name}"))
        if repo is None or (repo.private and self.role is None):
            raise HubError(401 if self.role is None else 404, "Repository not found", "RepoNotFound")
        return repo

    def _commit(self, repo: Repo, revision: str) -> Commit:
        sha = repo.resolve(unquote(revision))
        if sha is None:
            raise HubError(404, f"Invalid rev id: {unquote(revision)}", "RevisionNotFound")
        return repo.commits[sha]

    def _branch(self, repo: Repo, revision: str) -> str:
        branch = unquote(revision)
        if branch not in repo.branches:
            raise HubError(404, f"Invalid rev id: {branch} is not a branch", "RevisionNotFound")
        return branch

    def _json(self) -> dict:
        raw = self._body()
        return json.loads(raw) if raw else {}

    # ------------------------------------------------------------------ the API
    def whoami(self, query) -> None:
        if self.role is None:
            raise HubError(401, "You must be authenticated")
        self._send(200, {"type": "user", "name": USER, "auth": {"accessToken": {"role": self.role}}})

    def create_repo(self, query) -> None:
        self._need_write()
        body = self._json()
        repo_type = body.get("type") or "model"
        repo_id = f"{body.get('organization') or USER}/{body['name']}"
        prefix = "datasets/" if repo_type == "dataset" else ""
        with self.hub.lock:
            if (repo_type, repo_id) in self.hub.repos:  # the hub names the repo's url in its 409 too
                raise HubError(409, "You already created this repo", body={"url": f"{self.hub.url}/{prefix}{repo_id}"})
            self.hub.create_repo(repo_type, repo_id, bool(body.get("private")))
        self._send(200, {"url": f"{self.hub.url}/{prefix}{repo_id}", "name": repo_id, "id": repo_id})

    def repo_info(self, query, type, ns, name, revision=None) -> None:
        repo = self._repo(type, ns, name)
        commit = self._commit(repo, revision or "main")
        siblings = [{"rfilename": p, "size": e.size, "blobId": e.oid(self.hub.blobs[e.sha256])}
                    for p, e in sorted(commit.files.items())]
        self._send(200, {"id": repo.id, "_id": repo.id, "author": repo.id.split("/")[0], "sha": commit.sha,
                         "private": repo.private, "gated": False, "disabled": False, "siblings": siblings,
                         "lastModified": commit.date, "createdAt": commit.date, "tags": [], "downloads": 0,
                         "likes": 0, "xetEnabled": False})

    def refs(self, query, type, ns, name) -> None:
        repo = self._repo(type, ns, name)

        def ref(kind: str, items: dict) -> list:
            return [{"name": k, "ref": f"refs/{kind}/{k}", "targetCommit": v} for k, v in sorted(items.items())]

        self._send(200, {"branches": ref("heads", repo.branches), "tags": ref("tags", repo.tags), "converts": []})

    def commits(self, query, type, ns, name, revision) -> None:
        repo = self._repo(type, ns, name)
        commit, out = self._commit(repo, revision), []
        while commit is not None:
            out.append({"id": commit.sha, "title": commit.title, "message": commit.message, "date": commit.date,
                        "authors": [{"user": USER}]})
            commit = repo.commits.get(commit.parent) if commit.parent else None
        self._send(200, out)

    def tree(self, query, type, ns, name, revision, path=None) -> None:
        repo = self._repo(type, ns, name)
        commit = self._commit(repo, revision)
        base = unquote(path).strip("/") + "/" if path else ""
        recursive = (query.get("recursive") or ["false"])[0].lower() in ("1", "true")
        if base and not any(p.startswith(base) for p in commit.files):
            raise HubError(404, f"{base} does not exist at {commit.sha}", "EntryNotFound")
        out, folders = [], set()
        for p, e in sorted(commit.files.items()):
            if not p.startswith(base):
                continue
            rest = p[len(base):].split("/")
            for depth in range(1, len(rest)):
                if recursive or depth == 1:
                    folders.add(base + "/".join(rest[:depth]))
            if recursive or len(rest) == 1:
                entry = {"type": "file", "path": p, "size": e.size, "oid": e.oid(self.hub.blobs[e.sha256])}
                if e.lfs:
                    entry["lfs"] = {"oid": e.sha256, "size": e.size, "pointerSize": len(lfs_pointer(e.sha256,
                                                                                                   e.size))}
                out.append(entry)
        out += [{"type": "directory", "path": f, "oid": hashlib.sha1(f.encode()).hexdigest()} for f in sorted(folders)]
        self._send(200, out)

    def preupload(self, query, type, ns, name, revision) -> None:
        self._need_write()
        repo = self._repo(type, ns, name)
        current = repo.commits[repo.branches[self._branch(repo, revision)]]
        files = []
        for f in self._json().get("files", []):
            sample = base64.b64decode(f["sample"])
            mode = "lfs" if b"\0" in sample or f["size"] > REGULAR_MAX_BYTES else "regular"
            have = current.files.get(f["path"])
            oid = None
            if have is not None:  # what the client compares its own oid with to skip an unchanged file
                oid = have.sha256 if have.lfs else have.oid(self.hub.blobs[have.sha256])
            files.append({"path": f["path"], "uploadMode": mode, "shouldIgnore": False, "oid": oid})
        self._send(200, {"files": files, "commitOid": current.sha})

    def lfs_batch(self, query, prefix, ns, name) -> None:
        self._need_write()
        repo = self._repo(prefix or "models", ns, name)
        objects = []
        for obj in self._json().get("objects", []):
            item = {"oid": obj["oid"], "size": obj["size"], "authenticated": True}
            if obj["oid"] not in repo.lfs:  # a pre-signed upload URL, as the hub hands out (no token needed there)
                href = f"{self.hub.url}/lfs-upload/{prefix or ''}{repo.id}/{obj['oid']}"
                item["actions"] = {"upload": {"href": href, "header": {}}}
            objects.append(item)
        self._send(200, {"transfer": "basic", "objects": objects}, content_type="application/vnd.git-lfs+json")

    def lfs_upload(self, query, prefix, ns, name, oid) -> None:
        repo = self.hub.repos[(_type_of(prefix or "models"), f"{ns}/{name}")]
        if self.hub._take_cut("lfs"):
            self._drop()
        data = self._body()
        if hashlib.sha256(data).hexdigest() != oid:
            raise HubError(400, f"LFS object {oid}: the uploaded bytes do not hash to it")
        with self.hub.lock:
            self.hub.blobs[oid] = data
            repo.lfs.add(oid)
        self._send(200, b"")

    def commit(self, query, type, ns, name, revision) -> None:
        self._need_write()
        repo = self._repo(type, ns, name)
        branch = self._branch(repo, revision)
        if self.hub._take_cut("commit"):
            self._drop()
        lines = [json.loads(line) for line in self._body().splitlines() if line.strip()]
        header = next((item["value"] for item in lines if item["key"] == "header"), {})
        with self.hub.lock:
            head = repo.branches[branch]
            if header.get("parentCommit") and not head.startswith(header["parentCommit"]):
                raise HubError(412, f"parent commit {header['parentCommit']} is not the head of {branch}")
            files, new_blobs = dict(repo.commits[head].files), {}
            for item in lines:
                key, value = item["key"], item["value"]
                if key == "file":
                    data = base64.b64decode(value["content"])
                    sha256 = hashlib.sha256(data).hexdigest()
                    new_blobs[sha256] = data
                    files[value["path"]] = Entry(sha256, len(data), False)
                elif key == "lfsFile":
                    if value["oid"] not in repo.lfs:
                        raise HubError(400, f"{value['path']}: LFS object {value['oid']} was never uploaded")
                    files[value["path"]] = Entry(value["oid"], len(self.hub.blobs[value["oid"]]), True)
                elif key == "deletedFile":
                    if files.pop(value["path"], None) is None:
                        raise HubError(404, f"A file with this name doesn't exist: {value['path']}", "EntryNotFound")
                elif key == "deletedFolder":
                    prefix = value["path"].rstrip("/") + "/"
                    files = {p: e for p, e in files.items() if not p.startswith(prefix)}
            self.hub.blobs.update(new_blobs)
            sha = self.hub._new_commit(repo, head, files, header.get("summary", ""), header.get("description", ""))
            repo.branches[branch] = sha
        prefix = "datasets/" if repo.type == "dataset" else ""
        self._send(200, {"success": True, "commitOid": sha, "commitUrl": f"{self.hub.url}/{prefix}{repo.id}/commit/"
                                                                          f"{sha}", "pullRequestUrl": None})

    def branch(self, query, type, ns, name, branch) -> None:
        self._need_write()
        repo = self._repo(type, ns, name)
        branch = unquote(branch)
        if self.command == "DELETE":
            repo.branches.pop(self._branch(repo, branch))
            return self._send(200, {})
        start = self._json().get("startingPoint")
        with self.hub.lock:
            if branch in repo.branches:
                raise HubError(409, f"Reference refs/heads/{branch} already exists")
            repo.branches[branch] = self._commit(repo, start).sha if start else repo.branches["main"]
        self._send(200, {})

    def tag(self, query, type, ns, name, revision) -> None:
        self._need_write()
        repo = self._repo(type, ns, name)
        if self.command == "DELETE":
            tag = unquote(revision)
            if repo.tags.pop(tag, None) is None:
                raise HubError(404, f"Invalid rev id: {tag}", "RevisionNotFound")
            return self._send(200, {})
        body = self._json()
        with self.hub.lock:
            if body["tag"] in repo.tags:
                raise HubError(409, f"Tag {body['tag']} already exists")
            repo.tags[body["tag"]] = self._commit(repo, revision).sha
        self._send(200, {})

    def validate_yaml(self, query) -> None:
        import yaml

        content = self._json().get("content", "")
        match = re.match(r"^---\n(.*?)\n---\n", content, flags=re.S)
        try:
            meta = yaml.safe_load(match.group(1)) if match else {}
        except yaml.YAMLError as exc:
            raise HubError(400, f"invalid YAML: {exc}") from None
        if not isinstance(meta, dict):
            raise HubError(400, "the YAML metadata is not a mapping")
        self._send(200, {"errors": [], "warnings": []})

    def resolve(self, query, prefix, ns, name, revision, path) -> None:
        repo = self._repo(prefix or "models", ns, name)
        commit = self._commit(repo, revision)
        path = unquote(path)
        entry = commit.files.get(path)
        if entry is None:
            raise HubError(404, f"{path} does not exist at {commit.sha}", "EntryNotFound",
                           {"X-Repo-Commit": commit.sha})
        data = self.hub.blobs[entry.sha256]
        headers = {"X-Repo-Commit": commit.sha, "ETag": f'"{entry.oid(data)}"', "Accept-Ranges": "bytes"}
        if entry.lfs:
            headers.update({"X-Linked-Etag": f'"{entry.sha256}"', "X-Linked-Size": entry.size})
        start = 0
        ranged = re.fullmatch(r"bytes=(\d+)-", self.headers.get("Range", ""))
        if ranged and self.command == "GET":
            start = int(ranged.group(1))
            headers["Content-Range"] = f"bytes {start}-{len(data) - 1}/{len(data)}"
        headers["Content-Length"] = len(data) - start
        self._send(206 if start else 200, data[start:], headers, content_type="application/octet-stream")


API = rf"/api/{TYPE}/{REPO}"
ROUTES = [
    ("GET", r"/api/whoami-v2", _Handler.whoami),
    ("POST", r"/api/repos/create", _Handler.create_repo),
    ("POST", r"/api/validate-yaml", _Handler.validate_yaml),
    ("GET", rf"{API}/refs", _Handler.refs),
    ("GET", rf"{API}/commits/(?P<revision>[^/]+)", _Handler.commits),
    ("GET", rf"{API}/tree/(?P<revision>[^/]+)(?:/(?P<path>.+))?", _Handler.tree),
    ("POST", rf"{API}/preupload/(?P<revision>[^/]+)", _Handler.preupload),
    ("POST", rf"{API}/commit/(?P<revision>[^/]+)", _Handler.commit),
    ("POST", rf"{API}/branch/(?P<branch>[^/]+)", _Handler.branch),
    ("DELETE", rf"{API}/branch/(?P<branch>[^/]+)", _Handler.branch),
    ("POST", rf"{API}/tag/(?P<revision>[^/]+)", _Handler.tag),
    ("DELETE", rf"{API}/tag/(?P<revision>[^/]+)", _Handler.tag),
    ("GET", rf"{API}(?:/revision/(?P<revision>[^/]+))?", _Handler.repo_info),
    ("POST", rf"/(?P<prefix>datasets/)?{REPO}\.git/info/lfs/objects/batch", _Handler.lfs_batch),
    ("PUT", rf"/lfs-upload/(?P<prefix>datasets/)?{REPO}/(?P<oid>[0-9a-f]{{64}})", _Handler.lfs_upload),
    ("GET", rf"/(?P<prefix>datasets/)?{REPO}/resolve/(?P<revision>[^/]+)/(?P<path>.+)", _Handler.resolve),
]

__all__ = ["READ_TOKEN", "WRITE_TOKEN", "LoopbackHub"]
