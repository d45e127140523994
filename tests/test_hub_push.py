"""`lerobot-precise-labels push` against a Hub stand-in on loopback (tests/hub_server.py).

The CLI runs as a subprocess with ``HF_ENDPOINT`` pointing at the stand-in, so LeRobot's ``push_to_hub`` and
``huggingface_hub``'s real client code (create_repo, preupload, git-LFS batch + upload + verify, NDJSON
commit, the dataset card, delete_tag / create_tag) do the work. The files are then read back through
``huggingface_hub`` (``snapshot_download`` at the ``v3.0`` tag) and compared byte for byte.

``HF_HUB_DISABLE_XET=1``: huggingface_hub 1.x would otherwise upload through Xet storage, which the stand-in
does not speak (see its docstring). Proxies point at a closed loopback port, with loopback exempted, so any
request to another host (huggingface.co included) fails at once instead of leaving the machine; the
in-process read-back is watched through an audit hook and fails the test if it resolves any other host.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from hub_server import local_hub, serve_hub  # noqa: F401  (local_hub is a fixture)

from lerobot_precise_labels.contract import ACCURACY_FILE, SIDECAR

REPO_ID = "user/ds"
METHOD = "colour segmentation, articulated scene->model point-to-plane ICP (pose + opening)"
ACCURACY = {
    "episodes": 2, "frames": 12,
    "position_error_mm": {"median": 1.2345, "p95": 3.4567, "max": 7.891},
    "rotation_error_deg": {"median": 0.4321, "p95": 1.9876, "max": 4.5678},
    "opening_error_mm": {"median": 0.2468, "p95": 0.8642, "max": 1.3579},
    "gripper_command_agreement": 0.9876, "flagged_frames": 1, "reinitialised_frames": 0,
}


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory) -> Path:
    """A real LeRobot v3.0 dataset without the simulator: 2 episodes x 6 frames of float state/action and one
    32x32 video stream, plus our labelling sidecar and an eval-labels accuracy report (under a second
    once LeRobot is imported)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path_factory.mktemp("hub_push") / "ds"
    features = {
        "observation.state": {"dtype": "float32", "shape": (10,), "names": None},
        "action": {"dtype": "float32", "shape": (10,), "names": None},
        "observation.images.front": {"dtype": "video", "shape": (32, 32, 3),
                                     "names": ["height", "width", "channels"]},
    }
    dataset = LeRobotDataset.create(REPO_ID, fps=20, features=features, root=root, robot_type="iiwa")
    rng = np.random.default_rng(0)
    for _ in range(2):
        for _ in range(6):
            dataset.add_frame({"observation.state": rng.random(10, dtype=np.float32),
                               "action": rng.random(10, dtype=np.float32),
                               "observation.images.front": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
                               "task": "lift the cube"})
        dataset.save_episode()
    dataset.finalize()
    (root / SIDECAR).write_text(json.dumps({
        "labelled": True, "repo_id": REPO_ID, "role": "hd", "task": "lift", "robot": "iiwa",
        "labelling": {"method": METHOD, "oracle": False, "source_dataset": "/data/lift_iiwa"}}, indent=1))
    (root / ACCURACY_FILE).write_text(json.dumps({"root": str(root), **ACCURACY}, indent=1))
    return root


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _push(root: Path, endpoint: str, tmp_path: Path, token: str = "hf_test") -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HF_") and "proxy" not in k.lower()}
    trap = f"http://127.0.0.1:{_closed_port()}"  # any request that is not for loopback fails here
    for name in ("http_proxy", "https_proxy", "all_proxy"):
        env[name] = env[name.upper()] = trap
    env["no_proxy"] = env["NO_PROXY"] = "127.0.0.1,localhost"
    env.update(HF_ENDPOINT=endpoint, HF_TOKEN=token, HF_HOME=str(tmp_path / "hf_home"), HF_HUB_DISABLE_XET="1",
               HF_HUB_DISABLE_TELEMETRY="1", HF_HUB_DISABLE_PROGRESS_BARS="1")
    return subprocess.run([sys.executable, "-m", "lerobot_precise_labels.cli", "push", f"--root={root}",
                           f"--repo_id={REPO_ID}", "--private=true"], env=env, capture_output=True, text=True,
                          timeout=300)


def _local_files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _card(readme: str) -> tuple[dict, str]:
    _, front, body = readme.split("---\n", 2)
    return yaml.safe_load(front), body


_LOOPBACK = ("127.0.0.1", "::1", "localhost")
_outbound: list = []  # non-loopback hosts this process tried to reach while ``hub_client`` was in use
_watch = threading.Event()


def _audit(event: str, args: tuple) -> None:
    if _watch.is_set() and event in ("socket.getaddrinfo", "socket.connect"):
        host = args[0] if event == "socket.getaddrinfo" else args[1]
        host = host[0] if isinstance(host, tuple) else host
        if isinstance(host, str | bytes) and (host.decode() if isinstance(host, bytes) else host) not in _LOOPBACK:
            _outbound.append((event, host))


sys.addaudithook(_audit)


@pytest.fixture
def hub_client(local_hub, monkeypatch):  # noqa: F811
    """``HfApi`` on the stand-in for reading back in this process; fails the test if anything else was reached."""
    from huggingface_hub import HfApi, constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)  # in case the test run itself is offline
    monkeypatch.setattr(constants, "HF_HUB_DISABLE_TELEMETRY", True)  # no agent-registry fetch from huggingface.co
    _outbound.clear()
    _watch.set()
    try:
        yield HfApi(endpoint=local_hub.endpoint, token="hf_test")
    finally:
        _watch.clear()
    assert _outbound == [], f"the read-back left loopback: {_outbound}"


def _download(api, tmp_path: Path) -> dict[str, bytes]:
    """Every file at the ``v3.0`` tag, read back with huggingface_hub's own download code."""
    folder = Path(api.snapshot_download(REPO_ID, repo_type="dataset", revision="v3.0",
                                        cache_dir=tmp_path / "download_cache"))
    return _local_files(folder)


def test_push_uploads_every_file_and_the_card(tiny_dataset, local_hub, hub_client, tmp_path):  # noqa: F811
    root = tmp_path / "ds"
    shutil.copytree(tiny_dataset, root)
    local = _local_files(root)
    assert any(p.endswith(".parquet") and p.startswith("data/") for p in local)
    assert any(p.endswith(".mp4") for p in local) and "meta/info.json" in local

    proc = _push(root, local_hub.endpoint, tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["repo_id"] == REPO_ID and result["private"] is True
    assert _local_files(root) == local  # pushing never touches the local dataset
    assert local_hub.unhandled == []

    repo = local_hub.repos[REPO_ID]
    assert repo.repo_type == "dataset" and repo.private
    info = hub_client.dataset_info(REPO_ID)
    assert info.private is True
    refs = hub_client.list_repo_refs(REPO_ID, repo_type="dataset")
    assert [(t.name, t.target_commit) for t in refs.tags] == [("v3.0", repo.main)]

    # binary files went through the LFS negotiation, not inline in the commit
    lfs_paths = {p for p, c in repo.files().items() if hashlib.sha256(c).hexdigest() in local_hub.lfs}
    assert {p for p in local if p.endswith((".parquet", ".mp4"))} <= lfs_paths
    assert sum(1 for method, path in local_hub.requests if method == "PUT") == len(lfs_paths)

    remote = _download(hub_client, tmp_path)
    assert set(remote) == set(local) | {".gitattributes", "README.md"}
    for path, content in local.items():
        assert remote[path] == content, f"{path} differs on the Hub"

    meta, body = _card(remote["README.md"].decode())
    assert {"LeRobot", "lerobot-precise-labels", "estimated-actions", "robosuite"} <= set(meta["tags"])
    assert f"- Method: {METHOD}." in body
    for row, stats in (("position (mm)", ACCURACY["position_error_mm"]),
                       ("rotation (deg)", ACCURACY["rotation_error_deg"]),
                       ("opening (mm)", ACCURACY["opening_error_mm"])):
        assert f"| {row} | {stats['median']} | {stats['p95']} | {stats['max']} |" in body
    assert "Gripper-command agreement: 0.9876; flagged frames: 1." in body

    # pushing again after a new eval-labels run: the repo exists (409 on create), unchanged files are not
    # sent again, the card gets the new numbers and v3.0 is deleted and re-created on the new head
    first_head, puts = repo.main, sum(1 for method, _ in local_hub.requests if method == "PUT")
    accuracy = json.loads((root / ACCURACY_FILE).read_text())
    accuracy["position_error_mm"]["median"] = 0.9999
    (root / ACCURACY_FILE).write_text(json.dumps(accuracy))
    proc = _push(root, local_hub.endpoint, tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert ("DELETE", f"/api/datasets/{REPO_ID}/tag/v3.0") in local_hub.requests
    assert repo.main != first_head and repo.tags == {"v3.0": repo.main}
    assert sum(1 for method, _ in local_hub.requests if method == "PUT") == puts
    assert repo.files()[ACCURACY_FILE] == (root / ACCURACY_FILE).read_bytes()
    assert "| position (mm) | 0.9999 | 3.4567 | 7.891 |" in repo.files()["README.md"].decode()


def test_push_with_a_rejected_token_fails_fast_and_uploads_nothing(tiny_dataset, tmp_path):
    with serve_hub(tokens={"hf_someone_else"}) as hub:
        proc = _push(tiny_dataset, hub.endpoint, tmp_path, token="hf_test")
    assert proc.returncode != 0
    assert "rejected the token (HTTP 401)" in proc.stderr
    assert hub.requests == [("GET", "/api/whoami-v2")]
    assert hub.repos == {} and hub.lfs == {}
