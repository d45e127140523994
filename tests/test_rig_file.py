"""--rig=file for generate and convert: a user's own cameras without editing code."""

from __future__ import annotations

import json

import h5py
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_precise_labels.contract import depth_key
from lerobot_precise_labels.conversion.convert import ConvertConfig, convert
from lerobot_precise_labels.conversion.sources import ConversionInputError
from lerobot_precise_labels.sim.generate import GenerateConfig, generate
from lerobot_precise_labels.sim.rig import RigConfig, load_rig_file

TWO_CAMERAS = """\
reconstruction_height_px: 64
reconstruction_width_px: 64
reconstruction_cameras:
  - {name: cam_a, pos_m: [0.8, 0.4, 1.4], lookat_m: [0.0, 0.0, 0.9], fovy_deg: 50}
  - {name: cam_b, pos_m: [0.8, -0.4, 1.4], lookat_m: [0.0, 0.0, 0.9]}
"""


def test_rig_file_reads_yaml_and_json_and_refuses_nonsense(tmp_path):
    y = tmp_path / "rig.yaml"
    y.write_text(TWO_CAMERAS)
    rig = load_rig_file(y)
    assert [c.name for c in rig.reconstruction_cameras] == ["cam_a", "cam_b"]
    assert rig.reconstruction_cameras[1].fovy_deg == 45.0 and rig.reconstruction_height_px == 64
    assert rig.wrist_camera == RigConfig().wrist_camera  # fields left out keep their defaults
    j = tmp_path / "rig.json"
    j.write_text(json.dumps(rig.to_dict()))
    assert load_rig_file(j) == rig
    bad = tmp_path / "bad.yaml"
    bad.write_text("reconstruction_cams: []\n")
    with pytest.raises(ValueError, match=r"--rig=.*bad\.yaml: unknown field\(s\) \['reconstruction_cams'\]"):
        load_rig_file(bad)
    bad.write_text(TWO_CAMERAS + "policy_cameras: [frontview]\n")
    with pytest.raises(ValueError, match="policy_cameras \\['frontview'\\] differ from the dataset contract"):
        load_rig_file(bad)
    bad.write_text("reconstruction_cameras:\n  - {name: c, pos_m: [1, 0], lookat_m: [0, 0, 1]}\n")
    with pytest.raises(ValueError, match=r"camera 'c': pos_m needs 3 finite numbers \(metres\), got \[1, 0\]"):
        load_rig_file(bad)
    for text, says in (("reconstruction_height_px: 0\n", r"reconstruction_height_px must be an even whole number of "
                                                          r"pixels >= 16, got 0"),
                       ("reconstruction_width_px: -64\n", r"reconstruction_width_px .* got -64"),
                       ("reconstruction_width_px: 65\n", r"reconstruction_width_px .* got 65"),
                       ("policy_height_px: big\n", r"policy_height_px .* got 'big'"),
                       ("reconstruction_cameras:\n  - {name: c, lookat_m: [0, 0, 1]}\n",
                        r"reconstruction_cameras\[0\] \('c'\) lacks \['pos_m'\]"),
                       ("reconstruction_cameras:\n  - {name: c, pos_m: [1, 0, 1], lookat_m: [0, 0, 1], fovy_deg: 0}\n",
                        r"camera 'c': fovy_deg must be in \(0, 180\)")):
        bad.write_text(text)
        with pytest.raises(ValueError, match=rf"--rig=.*bad\.yaml: {says}"):
            load_rig_file(bad)
    with pytest.raises(ValueError, match=r"--reconstruction_size_px=65: reconstruction_height_px must be an even"):
        GenerateConfig(reconstruction_size_px=65, output=tmp_path / "x.hdf5")
    with pytest.raises(ValueError, match="contradicts --rig="):
        GenerateConfig(rig=y, reconstruction_size_px=128, output=tmp_path / "x.hdf5")
    assert not (tmp_path / "x.hdf5").exists()


def test_generate_and_convert_with_a_rig_file(tmp_path):
    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text(TWO_CAMERAS)
    src = tmp_path / "lift.hdf5"
    generate(GenerateConfig(task="lift", robot="iiwa", episodes=1, seed=3, output=src, rig=rig_file),
             show_progress=False)
    with h5py.File(src, "r") as f:
        rig = json.loads(f["data"].attrs["env_args"])["env_kwargs"]["rig"]
    assert [c["name"] for c in rig["reconstruction_cameras"]] == ["cam_a", "cam_b"]
    out = tmp_path / "hd"
    convert(ConvertConfig(input=src, output_root=out, repo_id="local/rigfile", policy_views=False), show_progress=False)
    ds = LeRobotDataset("local/rigfile", root=out)
    assert sorted(k for k in ds.meta.features if "depth" in k) == [depth_key("cam_a"), depth_key("cam_b")]
    assert tuple(ds.meta.features[depth_key("cam_a")]["shape"][:2]) == (64, 64)
    other = tmp_path / "other.yaml"
    other.write_text(TWO_CAMERAS.replace("64", "96"))
    with pytest.raises(ConversionInputError, match="recorded with its own camera rig, which differs from --rig="):
        convert(ConvertConfig(input=src, output_root=tmp_path / "hd2", repo_id="local/x", rig=other),
                show_progress=False)
    assert not (tmp_path / "hd2").exists() and not (tmp_path / "hd2.partial").exists()
