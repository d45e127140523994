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
