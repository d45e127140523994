"""Pushing fails fast and clearly without a token or a reachable Hub, before any work is done.

(The push itself, against a loopback server speaking the Hub's API, is issue 6's test.)
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time


def _cli(args, env_overrides, tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("HF_")}
    env.update(HF_HOME=str(tmp_path / "hf_home"), **env_overrides)  # no stored token either
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "lerobot_precise_labels.cli", *args], env=env,
                          capture_output=True, text=True, timeout=120)
    return proc, time.perf_counter() - t0


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_label_push_without_token_fails_before_labelling(tmp_path):
    out = tmp_path / "labelled"
    proc, _ = _cli(["label", f"--input_root={tmp_path / 'missing'}", f"--output_root={out}",
                    "--repo_id=user/x", "--push_to_hub=true"], {}, tmp_path)
    assert proc.returncode != 0
    assert "no Hugging Face token" in proc.stderr
    assert not out.exists() and not (tmp_path / "labelled.partial").exists()


def test_push_to_unreachable_hub_fails_fast(tmp_path):
    root = tmp_path / "ds"
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text("{}")
    port = _closed_port()
    proc, seconds = _cli(["push", f"--root={root}", "--repo_id=user/x"],
                         {"HF_TOKEN": "hf_test", "HF_ENDPOINT": f"http://127.0.0.1:{port}"}, tmp_path)
    assert proc.returncode != 0
    assert f"cannot reach the Hub at http://127.0.0.1:{port}" in proc.stderr
    assert seconds < 60  # one attempt, no retry loop (interpreter start-up included)


def test_push_in_offline_mode_says_so(tmp_path):
    root = tmp_path / "ds"
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text("{}")
    proc, _ = _cli(["push", f"--root={root}", "--repo_id=user/x"], {"HF_TOKEN": "hf_test", "HF_HUB_OFFLINE": "1"},
                   tmp_path)
    assert proc.returncode != 0 and "HF_HUB_OFFLINE" in proc.stderr
