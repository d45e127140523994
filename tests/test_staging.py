"""scale/staging.py: the one place convert, label and mix stage their outputs."""

from __future__ import annotations

import json

import pytest

from lerobot_precise_labels.scale.staging import JOB_FILE, fresh_stage, open_stage, partial_dir, publish


def test_resumable_stage_refuses_what_it_must(tmp_path):
    out = tmp_path / "ds"
    record = {"input": "a.hdf5", "config": {"depth_codec": "lossless"}}
    partial, run_id = open_stage(out, record, resume=False, what="conversion", subdirs=("episodes",))
    assert partial == partial_dir(out) == tmp_path / "ds.partial" and (partial / "episodes").is_dir()
    assert json.loads((partial / JOB_FILE).read_text()) == record and len(run_id) == 8
    with pytest.raises(FileExistsError, match=r"ds\.partial holds an interrupted conversion; pass --resume=true"):
        open_stage(out, record, resume=False, what="conversion")
    again, same_id = open_stage(out, record, resume=True, what="conversion")
    assert again == partial and same_id == run_id  # a resume keeps the run id (executor logs)
    with pytest.raises(ValueError, match="cannot resume .*ds.partial: it was started with another labeller"):
        open_stage(out, {**record, "input": "b.hdf5"}, resume=True, what="labelling run",
                   mismatch="another labeller configuration")
    (partial / "built").mkdir()
    (partial / "built" / "x.txt").write_text("done")
    publish(partial / "built", out, partial)
    assert (out / "x.txt").read_text() == "done" and not partial.exists()
    with pytest.raises(FileExistsError, match=r"ds exists; choose another --output_root"):
        open_stage(out, record, resume=True, what="conversion")
    with pytest.raises(FileExistsError, match=r"ds exists"):
        fresh_stage(out)


def test_fresh_stage_starts_empty(tmp_path):
    out = tmp_path / "mix"
    stale = partial_dir(out) / "td_slim"
    stale.mkdir(parents=True)
    partial = fresh_stage(out)
    assert partial.is_dir() and not any(partial.iterdir())


def _holder(out, seconds):
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import time
        from lerobot_precise_labels.scale.staging import hold_writer_lock
        hold_writer_lock({str(out)!r})
        print("held", flush=True)
        time.sleep({seconds})
    """)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "held"
    return child


def test_one_writer_per_output_root_until_its_process_dies(tmp_path):
    import os
    import signal

    from lerobot_precise_labels.scale.staging import OutputBusy, open_stage, partial_dir, publish

    out = tmp_path / "labelled"
    child = _holder(out, 60)
    with pytest.raises(OutputBusy, match=rf"labelled is being written by another run: process {child.pid} .*since "):
        open_stage(out, {"a": 1}, resume=True, what="labelling run")
    assert not partial_dir(out).exists()
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    partial, _ = open_stage(out, {"a": 1}, resume=False, what="labelling run")  # the dead holder's lock is free
    (partial / "dataset").mkdir()
    publish(partial / "dataset", out, partial)
    assert out.is_dir() and not (tmp_path / "labelled.lock").exists()


def test_workers_die_with_their_parent(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import textwrap
    import time

    code = textwrap.dedent(f"""
        import multiprocessing as mp, time
        def work(path):
            from lerobot_precise_labels.scale.processes import die_with_parent
            assert die_with_parent()
            open(path, "w").write(str(__import__("os").getpid()))
            time.sleep(120)
        if __name__ == "__main__":
            p = mp.get_context("spawn").Process(target=work, args=({str(tmp_path / 'worker.pid')!r},))
            p.start()
            time.sleep(120)
    """)
    script = tmp_path / "parent.py"
    script.write_text(code)
    parent = subprocess.Popen([sys.executable, str(script)])
    pid_file = tmp_path / "worker.pid"
    for _ in range(300):
        if pid_file.exists() and pid_file.read_text():
            break
        time.sleep(0.1)
    worker = int(pid_file.read_text())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    for _ in range(50):
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(worker, signal.SIGKILL)
        raise AssertionError(f"worker {worker} outlived its parent")
