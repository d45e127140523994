"""A small Hugging Face Hub stand-in on 127.0.0.1, for pushing and reading back real datasets in tests.

It speaks just enough of the Hub's HTTP API for ``huggingface_hub`` 1.x (checked against 1.33) to run its
real upload and download code, unchanged, against ``HF_ENDPOINT=<endpoint>``:

=====================================================================  ==========================================
request                                                                used by
=====================================================================  ==========================================
``GET  /api/whoami-v2``                                                ``whoami``, our ``check_hub_access``
``GET  /api/agent-harnesses``                                          user-agent telemetry (an empty registry)
``POST /api/repos/create``                                             ``create_repo`` (409 when it exists)
``POST /api/validate-yaml``                                            README.md checks in ``create_commit``
``POST /api/{type}s/{repo}/preupload/{rev}``                           upload modes: ``regular`` or ``lfs``
``POST /{prefix}{repo}.git/info/lfs/objects/batch``                    git-LFS batch API, ``basic`` transfer
``PUT  /lfs/upload/{oid}``, ``POST /lfs/verify/{oid}``                 the upload and verify URLs it hands out
``POST /api/{type}s/{repo}/commit/{rev}``                              NDJSON commit (``file``, ``lfsFile``, deletes)
``POST /api/{type}s/{repo}/tag/{rev}``, ``DELETE .../tag/{tag}``       ``create_tag``, ``delete_tag``
``GET  /api/{type}s/{repo}[/revision/{rev}]``, ``.../refs``            ``repo_info`` / ``dataset_info``, refs
``GET  /api/{type}s/{repo}/tree/{rev}[/{path}]``                       ``list_repo_tree`` (always recursive)
``HEAD|GET /{prefix}{repo}/resolve/{rev}/{path}``                      ``hf_hub_download``, ``snapshot_download``
=====================================================================  ==========================================

Not spoken: Xet storage. ``huggingface_hub`` 1.x uploads through Xet whenever ``hf_xet`` is installed,
deciding on the client side, so clients of this server must run with ``HF_HUB_DISABLE_XET=1``: they then
take the git-LFS path above (preupload, LFS batch, PUT, verify, commit), which the Hub also serves.
Pull requests, branches other than ``main`` and multipart LFS uploads are not spoken either.

Every authenticated request must carry ``Authorization: Bearer <token>`` with a token from ``tokens``
(401 otherwise); private repos are readable only with one. The server keeps everything in memory:
``hub.repos[repo_id]`` holds the repo type, the visibility, the commits (each a full ``{path: bytes}``
snapshot), ``main`` and the tags. ``hub.requests`` logs ``(method, path)`` of every request and
``hub.unhandled`` those that no route took (a test can assert it is empty).
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import unquote, urlsplit

import pytest
import yaml

USER = "user"
LFS_SUFFIXES = (".parquet", ".arrow", ".mp4", ".png", ".jpg", ".jpeg", ".tiff", ".bin", ".safetensors", ".hdf5")
LFS_MIN_SIZE = 10 * 1024 * 1024  # the Hub's limit for regular (non-LFS) files
URL_PREFIX = {"model": "", "dataset": "datasets/", "space": "spaces/"}


@dataclass
class Repo:
    repo_id: str
    repo_type: str
    private: bool
    commits: dict[str, dict[str, bytes]] = field(default_factory=dict)  # sha -> {path: content}
    main: str = ""  # sha of the head of main
    tags: dict[str, str] = field(default_factory=dict)  # tag -> sha

    def sha(self, revision: str = "main") -> str:
        """The commit a branch (``main``), tag or commit sha names."""
        sha = self.main if revision == "main" else self.tags.get(revision, revision)
        if sha not in self.commits:
            raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
        return sha

    def files(self, revision: str = "main") -> dict[str, bytes]:
        """The files at a branch, tag or commit: ``{path: content}``."""
        return self.commits[self.sha(revision)]


class HubError(Exception):
    def __init__(self, status: int, message: str, error_code: str | None = None, **extra):
        super().__init__(message)
        self.status, self.message, self.error_code, self.extra = status, message, error_code, extra


def _git_blob_sha1(data: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


class LocalHub:
    """The server's state and routes; ``serve_hub`` runs it on a free loopback port."""

    def __init__(self, tokens=("hf_test",)):
        self.tokens = set(tokens)
        self.endpoint = ""  # set once the port is known
        self.repos: dict[str, Repo] = {}
        self.lfs: dict[str, bytes] = {}  # sha256 hex -> content (the LFS store, shared by all repos)
        self.requests: list[tuple[str, str]] = []
        self.unhandled: list[tuple[str, str]] = []
        self.lock = threading.Lock()

    # -- helpers -------------------------------------------------------------------------------
    def _authed(self, headers) -> bool:
        auth = headers.get("Authorization", "")
        return auth.startswith("Bearer ") and auth[len("Bearer "):] in self.tokens

    def _require_auth(self, headers):
        if not self._authed(headers):
            raise HubError(401, "Invalid credentials in Authorization header")

    def _repo(self, repo_type: str, repo_id: str, headers) -> Repo:
        repo = self.repos.get(repo_id)
        if repo is None or repo.repo_type != repo_type or (repo.private and not self._authed(headers)):
            raise HubError(404, f"Repository Not Found for {repo_type} {repo_id}", "RepoNotFound")
        return repo

    def _commit(self, repo: Repo, files: dict[str, bytes]) -> str:
        sha = hashlib.sha1(json.dumps([repo.main, sorted((p, hashlib.sha256(c).hexdigest())
                                                          for p, c in files.items())]).encode()).hexdigest()
        repo.commits[sha] = files
        repo.main = sha
        return sha

    def _repo_json(self, repo: Repo, sha: str) -> dict:
        return {"id": repo.repo_id, "author": repo.repo_id.split("/")[0], "sha": sha, "private": repo.private,
                "siblings": [{"rfilename": p, "size": len(c)} for p, c in sorted(repo.commits[sha].items())]}

    # -- dispatch ------------------------------------------------------------------------------
    def handle(self, method: str, path: str, headers, body: bytes):
        """``(status, headers, body)`` for one request; ``body`` is bytes, or a dict or list sent as JSON."""
        with self.lock:
            self.requests.append((method, path))
            try:
                return self._route(method, path, headers, body)
            except HubError as e:
                extra = {"X-Error-Code": e.error_code} if e.error_code else {}
                return e.status, {"X-Error-Message": e.message, **extra}, {"error": e.message, **e.extra}

    def _route(self, method, path, headers, body):
        if method == "GET" and path == "/api/whoami-v2":
            self._require_auth(headers)
            return 200, {}, {"type": "user", "id": "0" * 24, "name": USER, "fullname": USER, "orgs": [],
                             "auth": {"type": "access_token", "accessToken": {"displayName": "test", "role": "write"}}}
        if method == "GET" and path == "/api/agent-harnesses":  # huggingface_hub's best-effort agent detection
            return 200, {}, {"standardEnvVars": [], "harnesses": {}}
        if method == "POST" and path == "/api/repos/create":
            return self._create_repo(headers, json.loads(body))
        if method == "POST" and path == "/api/validate-yaml":
            return self._validate_yaml(json.loads(body))
        if m := re.fullmatch(r"/lfs/(upload|verify)/([0-9a-f]{64})", path):
            return self._lfs_object(method, m[1], m[2], headers, body)
        if method == "POST" and (m := re.fullmatch(r"/(datasets/|spaces/)?([^/]+/[^/]+)\.git/info/lfs/objects/batch",
                                                   path)):
            repo_type = {"datasets/": "dataset", "spaces/": "space"}.get(m[1] or "", "model")
            return self._lfs_batch(self._repo(repo_type, m[2], headers), headers, json.loads(body))
        if m := re.fullmatch(r"/api/(model|dataset|space)s/([^/]+/[^/]+)(?:/(.*))?", path):
            return self._repo_api(method, m[1], m[2], m[3] or "", headers, body)
        if method in ("GET", "HEAD") and (m := re.fullmatch(r"/(datasets/|spaces/)?([^/]+/[^/]+)/resolve/([^/]+)/(.+)",
                                                            path)):
            repo_type = {"datasets/": "dataset", "spaces/": "space"}.get(m[1] or "", "model")
            return self._resolve(self._repo(repo_type, m[2], headers), unquote(m[3]), unquote(m[4]), method)
        self.unhandled.append((method, path))
        return 404, {}, {"error": f"no route for {method} {path} in tests/hub_server.py"}

    # -- routes --------------------------------------------------------------------------------
    def _create_repo(self, headers, payload):
        self._require_auth(headers)
        repo_id = f"{payload.get('organization') or USER}/{payload['name']}"
        repo_type = payload.get("type") or "model"
        url = f"{self.endpoint}/{URL_PREFIX[repo_type]}{repo_id}"
        if repo_id in self.repos:  # the Hub's 409 carries the url too: create_repo(exist_ok=True) reads it
            raise HubError(409, f"You already created this {repo_type} repo", url=url)
        private = payload.get("visibility", "private" if payload.get("private") else "public") == "private"
        repo = self.repos[repo_id] = Repo(repo_id, repo_type, private)
        self._commit(repo, {".gitattributes": b"*.parquet filter=lfs diff=lfs merge=lfs -text\n"
                                              b"*.mp4 filter=lfs diff=lfs merge=lfs -text\n"})
        return 200, {}, {"url": url, "name": repo_id}

    def _validate_yaml(self, payload):
        match = re.match(r"^\s*---\r?\n(.*?)\r?\n---\s*(\r?\n|$)", payload.get("content", ""), re.S)
        try:
            meta = yaml.safe_load(match[1]) if match else {}
        except yaml.YAMLError as e:
            return 400, {}, {"errors": [{"message": f"invalid YAML: {e}"}], "warnings": []}
        if meta is not None and not isinstance(meta, dict):
            return 400, {}, {"errors": [{"message": "metadata must be a mapping"}], "warnings": []}
        return 200, {}, {"errors": [], "warnings": []}

    def _repo_api(self, method, repo_type, repo_id, rest, headers, body):
        if method == "GET" and (rest == "" or rest.startswith("revision/")):
            repo = self._repo(repo_type, repo_id, headers)
            return 200, {}, self._repo_json(repo, repo.sha(unquote(rest[len("revision/"):]) if rest else "main"))
        repo = self._repo(repo_type, repo_id, headers)
        if method == "GET" and rest == "refs":
            ref = lambda name, kind, sha: {"name": name, "ref": f"refs/{kind}/{name}", "targetCommit": sha}  # noqa: E731
            return 200, {}, {"branches": [ref("main", "heads", repo.main)], "converts": [], "pullRequests": [],
                             "tags": [ref(t, "tags", sha) for t, sha in sorted(repo.tags.items())]}
        if method == "GET" and rest.startswith("tree/"):  # always answered as if recursive=true
            revision, _, prefix = rest[len("tree/"):].partition("/")
            return self._tree(repo, unquote(revision), unquote(prefix))
        self._require_auth(headers)
        kind, _, revision = rest.partition("/")
        revision = unquote(revision)
        if kind == "preupload" and method == "POST":
            return self._preupload(repo, revision, json.loads(body))
        if kind == "commit" and method == "POST":
            return self._apply_commit(repo, revision, body)
        if kind == "tag" and method == "POST":
            tag = json.loads(body)["tag"]
            if tag in repo.tags:
                raise HubError(409, f"Tag {tag} already exists")
            repo.tags[tag] = repo.sha(revision)
            return 200, {}, {}
        if kind == "tag" and method == "DELETE":
            if repo.tags.pop(revision, None) is None:
                raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
            return 200, {}, {}
        self.unhandled.append((method, f"/api/{repo_type}s/{repo_id}/{rest}"))
        raise HubError(404, f"no route for {method} {rest!r} in tests/hub_server.py")

    def _tree(self, repo, revision, prefix):
        entries = []
        for path, content in sorted(repo.files(revision).items()):
            if prefix and not path.startswith(prefix.rstrip("/") + "/"):
                continue
            entry = {"type": "file", "path": path, "size": len(content), "oid": _git_blob_sha1(content)}
            if (sha256 := hashlib.sha256(content).hexdigest()) in self.lfs:
                entry["lfs"] = {"oid": sha256, "size": len(content), "pointerSize": 134}
            entries.append(entry)
        return 200, {}, entries

    def _preupload(self, repo, revision, payload):
        if revision != "main":
            raise HubError(400, "tests/hub_server.py only commits to main")
        current = repo.files()
        answers = []
        for f in payload["files"]:
            sample = base64.b64decode(f["sample"])
            lfs = f["path"].endswith(LFS_SUFFIXES) or b"\0" in sample or f["size"] >= LFS_MIN_SIZE
            old = current.get(f["path"])
            oid = None if old is None else (hashlib.sha256(old).hexdigest() if lfs else _git_blob_sha1(old))
            answers.append({"path": f["path"], "uploadMode": "lfs" if lfs else "regular", "shouldIgnore": False,
                            "oid": oid})
        return 200, {}, {"files": answers, "commitOid": repo.main}

    def _lfs_batch(self, repo, headers, payload):
        self._require_auth(headers)
        if payload.get("operation") != "upload" or "basic" not in payload.get("transfers", ["basic"]):
            raise HubError(400, "tests/hub_server.py speaks only the basic LFS upload transfer")
        objects = []
        for obj in payload["objects"]:
            entry = {"oid": obj["oid"], "size": obj["size"], "authenticated": True}
            if obj["oid"] not in self.lfs:  # already stored: no actions, the client skips the upload
                entry["actions"] = {"upload": {"href": f"{self.endpoint}/lfs/upload/{obj['oid']}"},
                                    "verify": {"href": f"{self.endpoint}/lfs/verify/{obj['oid']}"}}
            objects.append(entry)
        return 200, {"Content-Type": "application/vnd.git-lfs+json"}, {"transfer": "basic", "objects": objects,
                                                                       "hash_algo": "sha256"}

    def _lfs_object(self, method, action, oid, headers, body):
        if action == "upload" and method == "PUT":  # a pre-signed storage URL on the Hub: no Authorization
            if hashlib.sha256(body).hexdigest() != oid:
                raise HubError(400, f"uploaded content does not match its sha256 {oid}")
            self.lfs[oid] = body
            return 200, {"ETag": f'"{oid}"'}, b""
        if action == "verify" and method == "POST":
            self._require_auth(headers)
            want = json.loads(body)
            if oid not in self.lfs or len(self.lfs[oid]) != want.get("size"):
                raise HubError(404, f"LFS object {oid} missing or of the wrong size")
            return 200, {}, {}
        raise HubError(405, f"{method} not allowed on /lfs/{action}")

    def _apply_commit(self, repo, revision, body):
        if revision != "main":
            raise HubError(400, "tests/hub_server.py only commits to main")
        lines = [json.loads(line) for line in body.decode().splitlines() if line.strip()]
        if not lines or lines[0].get("key") != "header":
            raise HubError(400, "the commit payload must start with a header line")
        files = dict(repo.files())
        for line in lines[1:]:
            key, value = line["key"], line["value"]
            if key == "file":
                files[value["path"]] = base64.b64decode(value["content"])
            elif key == "lfsFile":
                if value["oid"] not in self.lfs or len(self.lfs[value["oid"]]) != value.get("size", -1):
                    raise HubError(422, f"LFS object {value['oid']} of {value['path']} was never uploaded")
                files[value["path"]] = self.lfs[value["oid"]]
            elif key == "deletedFile":
                files.pop(value["path"], None)
            elif key == "deletedFolder":
                prefix = value["path"].rstrip("/") + "/"
                files = {p: c for p, c in files.items() if not p.startswith(prefix)}
            else:
                raise HubError(400, f"unknown commit operation {key!r}")
        sha = self._commit(repo, files)
        url = f"{self.endpoint}/{URL_PREFIX[repo.repo_type]}{repo.repo_id}/commit/{sha}"
        return 200, {}, {"success": True, "commitOid": sha, "commitUrl": url, "pullRequestUrl": None}

    def _resolve(self, repo, revision, path, method):
        sha = repo.sha(revision)
        if path not in repo.commits[sha]:
            raise HubError(404, f"Entry not found: {path} at {revision}", "EntryNotFound")
        content = repo.commits[sha][path]
        etag = hashlib.sha256(content).hexdigest()
        # the body goes out for GET only, but HEAD gets its Content-Length too (hf_hub_download reads the size there)
        return 200, {"X-Repo-Commit": sha, "ETag": f'"{etag}"', "Content-Type": "application/octet-stream"}, content


class _Handler(BaseHTTPRequestHandler):
    hub: LocalHub  # set on the per-server subclass

    def _body(self) -> bytes:
        if self.headers.get("Transfer-Encoding", "").lower() == "chunked":
            chunks = []
            while (size := int(self.rfile.readline().split(b";")[0], 16)) > 0:
                chunks.append(self.rfile.read(size))
                self.rfile.readline()
            while self.rfile.readline() not in (b"\r\n", b"\n", b""):  # trailers
                pass
            return b"".join(chunks)
        return self.rfile.read(int(self.headers.get("Content-Length") or 0))

    def _serve(self):
        status, headers, body = self.hub.handle(self.command, urlsplit(self.path).path, self.headers, self._body())
        if isinstance(body, dict | list):
            body, headers = json.dumps(body).encode(), {"Content-Type": "application/json", **headers}
        self.send_response(status)
        for k, v in headers.items():
            self.send_header(k, v)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    do_GET = do_HEAD = do_POST = do_PUT = do_DELETE = _serve

    def log_message(self, *args):  # quiet: ``hub.requests`` has the log
        pass


class serve_hub:
    """``with serve_hub(tokens=...) as hub:`` runs a ``LocalHub`` on 127.0.0.1 at a free port."""

    def __init__(self, tokens=("hf_test",)):
        self.hub = LocalHub(tokens)

    def __enter__(self) -> LocalHub:
        handler = type("Handler", (_Handler,), {"hub": self.hub})
        self.server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.server.daemon_threads = True
        self.hub.endpoint = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, name="local-hub", daemon=True)
        self.thread.start()
        return self.hub

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(timeout=10)


@pytest.fixture
def local_hub():
    """A fresh ``LocalHub`` on loopback accepting the token ``hf_test``; ``local_hub.endpoint`` is its URL."""
    with serve_hub() as hub:
        yield hub

