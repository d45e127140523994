"""`mix`: exact, reproducible episode selection from real TD and HD datasets; clear refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_precise_labels.contract import SIDECAR
from lerobot_precise_labels.mixing.mix import MixConfig, MixError, mix, select_episodes

POLICY_KEYS = {"observation.images.agentview", "observation.images.wrist", "observation.state", "action",
               "observation.environment_state", "audit.embodiment", "audit.role", "audit.state_source",
               "audit.source_episode"}


def _episode_column(ds, key, episode):
    ep = ds.meta.episodes[episode]
    table = ds.hf_dataset.with_format("numpy")
    return np.asarray(table[key][int(ep["dataset_from_index"]):int(ep["dataset_to_index"])])


def test_selection_is_seeded_without_replacement_and_independent_per_source():
    a = select_episodes(50, 20, seed=0, stream=0)
    assert a == select_episodes(50, 20, seed=0, stream=0) and len(set(a)) == 20 and a == sorted(a)
    assert a != select_episodes(50, 20, seed=1, stream=0)
    assert a != select_episodes(50, 20, seed=0, stream=1)
    assert select_episodes(5, 5, 0, 0) == [0, 1, 2, 3, 4]
    with pytest.raises(MixError, match="asked for 6 episodes, the source has 5"):
        select_episodes(5, 6, 0, 0)


def test_mix_holds_exactly_the_picked_episodes_and_only_policy_streams(lift_td_hd, tmp_path):
    out = tmp_path / "mix"
    result = mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=2, hd_root=lift_td_hd["hd_labelled"],
                           hd_episodes=2, seed=3, output_root=out), show_progress=False)
    assert result["episodes"] == 4
    ds = LeRobotDataset("local/mix", root=out)
    user_keys = {k for k in ds.meta.features if k not in ("timestamp", "frame_index", "episode_index", "index",
                                                          "task_index")}
    assert user_keys == POLICY_KEYS  # no depth, no reconstruction views, no ground truth
    assert not any(k.startswith("observation.depth") for k in ds.meta.features)
    sidecar = json.loads((out / SIDECAR).read_text())
    picks = sidecar["mix"]["sources"]
    assert picks["td"]["episodes"] == select_episodes(3, 2, 3, 0)
    assert picks["hd"]["episodes"] == select_episodes(3, 2, 3, 1)
    # each source's provenance survives the mix (robot, role, labelling record with its action rule)
    assert picks["td"]["robot"] == "panda" and picks["hd"]["robot"] == "iiwa" and picks["hd"]["role"] == "hd"
    assert picks["hd"]["labelling"]["action_rule"]["type"] and "scene_env_args" in picks["hd"]
    sources = {"td": LeRobotDataset("local/lift_td", root=lift_td_hd["td"]),
               "hd": LeRobotDataset("local/lift_hd_labelled", root=lift_td_hd["hd_labelled"])}
    for rec in sidecar["mix"]["episodes"]:
        src = sources[rec["role"]]
        for key in ("observation.state", "action", "audit.role"):
            np.testing.assert_array_equal(_episode_column(ds, key, rec["mix_episode"]),
                                          _episode_column(src, key, rec["source_episode"]))
    roles = np.asarray(ds.hf_dataset.with_format("numpy")["audit.role"]).reshape(-1)
    assert set(roles.tolist()) == {0, 1}
    # statistics describe the mixed frames
    state = np.asarray(ds.hf_dataset.with_format("numpy")["observation.state"])
    np.testing.assert_allclose(ds.meta.stats["observation.state"]["mean"], state.mean(axis=0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(ds.meta.stats["observation.state"]["max"], state.max(axis=0), rtol=1e-6)
    # a decoded frame of the mix equals the source's frame (videos were kept, not re-rendered wrongly)
    first = sidecar["mix"]["episodes"][0]
    src = sources[first["role"]]
    a = ds[int(ds.meta.episodes[0]["dataset_from_index"])]["observation.images.agentview"]
    b = src[int(src.meta.episodes[first["source_episode"]]["dataset_from_index"])]["observation.images.agentview"]
    assert float((a - b).abs().mean()) < 0.02


def test_mix_is_reproducible_and_hd_only_works(lift_td_hd, tmp_path):
    kw = dict(td_root=lift_td_hd["td"], td_episodes=0, hd_root=lift_td_hd["hd_labelled"], hd_episodes=2, seed=5)
    r1 = mix(MixConfig(**kw, output_root=tmp_path / "a"), show_progress=False)
    r2 = mix(MixConfig(**kw, output_root=tmp_path / "b"), show_progress=False)
    s1, s2 = (json.loads((tmp_path / n / SIDECAR).read_text())["mix"]["sources"] for n in "ab")
    assert s1 == {k: {**v} for k, v in s2.items()} and r1["frames"] == r2["frames"] == 60
    assert "td" not in s1


def test_too_few_episodes_fails_naming_the_source_and_leaves_nothing(lift_td_hd, tmp_path):
    out = tmp_path / "mix"
    with pytest.raises(MixError, match=r"TD source .*td: asked for 4 episodes, the source has 3"):
        mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=4, hd_root=lift_td_hd["hd_labelled"], hd_episodes=1,
                      output_root=out), show_progress=False)
    assert not out.exists() and not out.with_name("mix.partial").exists()


def test_mismatched_sources_fail_clearly(lift_td_hd, tmp_path):
    out = tmp_path / "mix"
    with pytest.raises(MixError, match="is not labelled"):
        mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=1, hd_root=lift_td_hd["hd"], hd_episodes=1,
                      output_root=out), show_progress=False)
    with pytest.raises(MixError, match="holds TD episodes"):
        mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=1, hd_root=lift_td_hd["td"], hd_episodes=1,
                      output_root=out), show_progress=False)
    with pytest.raises(MixError, match="not a LeRobot dataset"):
        mix(MixConfig(td_root=tmp_path / "nothing", td_episodes=1, hd_root=None, hd_episodes=0, output_root=out),
            show_progress=False)
    assert not out.exists()


def test_low_dim_mix_has_no_camera_streams(lift_td_hd, tmp_path):
    out = tmp_path / "lowdim"
    mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=1, hd_root=lift_td_hd["hd_labelled"], hd_episodes=1,
                  output_root=out, images=False), show_progress=False)
    ds = LeRobotDataset("local/lowdim", root=out)
    assert not ds.meta.video_keys and not ds.meta.image_keys
    assert "observation.environment_state" in ds.meta.features and len(ds) == 60
    item = ds[0]
    assert item["observation.environment_state"].shape == (9,)  # Lift: the cube's position + 6D rotation


def test_oracle_labels_are_the_true_states_with_the_same_construction(lift_td_hd, tmp_path):
    from lerobot_precise_labels.labelling.episode import LabellerConfig, labels_from_ground_truth
    from lerobot_precise_labels.labelling.transform import LabelConfig, label_dataset

    out = tmp_path / "oracle"
    label_dataset(LabelConfig(input_root=lift_td_hd["hd"], output_root=out, oracle=True), show_progress=False)
    ds = LeRobotDataset("local/oracle", root=out)
    assert json.loads((out / SIDECAR).read_text())["labelling"]["oracle"] is True
    for e in range(ds.meta.total_episodes):
        true = _episode_column(ds, "audit.true_state", e)
        # the tracker's place holds the truth; state and action are the same construction
        # (temporal smoothers, action rule) applied to it
        np.testing.assert_allclose(_episode_column(ds, "label.raw_state", e), true, atol=1e-6)
        expected = labels_from_ground_truth(true, LabellerConfig())
        np.testing.assert_allclose(_episode_column(ds, "observation.state", e), expected.state, atol=1e-6)
        assert np.abs(expected.state[:, :3] - true[:, :3]).max() < 5e-4  # the smoother moves the truth < 0.5 mm
        action = _episode_column(ds, "action", e)
        np.testing.assert_allclose(action, expected.action, atol=1e-6)
        assert np.abs(action[:-1, :3] - true[1:, :3]).max() > 1e-4  # not the paper's pose at t+1


def test_a_source_with_the_old_object_state_layout_is_refused_naming_it(lift_td_hd, tmp_path):
    import shutil

    old = tmp_path / "td_old"
    shutil.copytree(lift_td_hd["td"], old)
    info_path = old / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["observation.environment_state"].update(
        shape=[7], names=[f"cube_main.{c}" for c in ("x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")])
    info_path.write_text(json.dumps(info))
    out = tmp_path / "mix"
    with pytest.raises(MixError, match=rf"TD source {old}: .*7 values per object.*re-convert"):
        mix(MixConfig(td_root=old, td_episodes=1, hd_root=lift_td_hd["hd_labelled"], hd_episodes=1,
                      output_root=out, images=False), show_progress=False)
    assert not out.exists()


def test_sources_without_a_role_mixes_and_repeated_episodes_are_refused(lift_td_hd, tmp_path):
    """A source's role comes from its sidecar, never from the flag it was given under; a mix is
    not a source; one demonstration is never in a mix twice, whatever the paths say."""
    import shutil

    out = tmp_path / "mix"
    first = tmp_path / "first_mix"
    mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=1, hd_root=lift_td_hd["hd_labelled"], hd_episodes=1,
                  output_root=first, images=False), show_progress=False)
    with pytest.raises(MixError, match=r"TD source .*first_mix is itself a mix .*sources \['hd', 'td'\]"):
        mix(MixConfig(td_root=first, td_episodes=1, hd_root=lift_td_hd["hd_labelled"], hd_episodes=1,
                      output_root=out, images=False), show_progress=False)
    bare = tmp_path / "bare"
    shutil.copytree(lift_td_hd["td"], bare)
    (bare / "meta" / "precise_labels.json").unlink()
    with pytest.raises(MixError, match=r"TD source .*bare has no role .*--role=td"):
        mix(MixConfig(td_root=bare, td_episodes=1, hd_root=lift_td_hd["hd_labelled"], hd_episodes=1,
                      output_root=out, images=False), show_progress=False)
    with pytest.raises(MixError, match=r"HD source .*bare has no role"):
        mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=1, hd_root=bare, hd_episodes=1, require_labelled_hd=False,
                      output_root=out, images=False), show_progress=False)
    # the TD demonstrations again, their sidecar claiming HD: caught by their content
    twin = tmp_path / "twin"
    shutil.copytree(lift_td_hd["td"], twin)
    sidecar = json.loads((twin / "meta" / "precise_labels.json").read_text())
    sidecar.update(role="hd", labelled=True)
    (twin / "meta" / "precise_labels.json").write_text(json.dumps(sidecar))
    with pytest.raises(MixError, match=r"HD source .*twin episode (\d) is the same demonstration as TD source .*td "
                                       r"episode \1"):
        mix(MixConfig(td_root=lift_td_hd["td"], td_episodes=3, hd_root=twin, hd_episodes=3, output_root=out,
                      images=False), show_progress=False)
    assert not out.exists() and not out.with_name("mix.partial").exists()


def test_first_pick_takes_the_first_episodes_whatever_the_source_size():
    assert select_episodes(200, 100, seed=0, stream=1, pick="first") == list(range(100))
    assert select_episodes(100, 100, seed=0, stream=1, pick="first") == select_episodes(100, 100, seed=0, stream=1)
    with pytest.raises(MixError, match="--pick='last'"):
        MixConfig(pick="last")


def test_hd_from_several_recording_sessions_is_one_pick_over_them_end_to_end(lift_td_hd, tmp_path):
    """`--more_hd_roots`: HD datasets of the same task (other sessions) after --hd_root, picked as
    one dataset of their episodes end to end. Made here by splitting the labelled HD dataset into
    two with LeRobot's own tools: the mix of both equals the whole, episode for episode. The same
    dataset twice is refused by path, and an overlapping one by content."""
    import shutil

    from lerobot.datasets.dataset_tools import delete_episodes

    whole = LeRobotDataset("local/lift_hd_labelled", root=lift_td_hd["hd_labelled"])
    sessions = []
    for name, drop in (("session_a", [1, 2]), ("session_b", [0])):
        part = delete_episodes(whole, drop, output_dir=tmp_path / name, repo_id=f"local/{name}")
        shutil.copy(lift_td_hd["hd_labelled"] / SIDECAR, part.root / SIDECAR)
        sessions.append(part.root)
    out = tmp_path / "mix"
    result = mix(MixConfig(td_root=None, td_episodes=0, hd_root=sessions[0], more_hd_roots=[sessions[1]],
                           hd_episodes=3, pick="first", output_root=out, images=False), show_progress=False)
    assert result["episodes"] == 3
    sources = json.loads((out / SIDECAR).read_text())["mix"]["sources"]
    assert sources["hd"]["episodes"] == [0] and sources["hd_2"]["episodes"] == [0, 1]
    ds = LeRobotDataset("local/mix", root=out)
    for e in range(3):
        for key in ("observation.state", "action"):
            np.testing.assert_array_equal(_episode_column(ds, key, e), _episode_column(whole, key, e))
    # seeded: 2 of the 3 episodes drawn over both sessions, the draw that a 3-episode source gives
    seeded = mix(MixConfig(td_root=None, td_episodes=0, hd_root=sessions[0], more_hd_roots=[sessions[1]],
                           hd_episodes=2, seed=4, output_root=tmp_path / "seeded", images=False), show_progress=False)
    assert seeded["episodes"] == 2
    picked = select_episodes(3, 2, 4, 1)
    got = json.loads((tmp_path / "seeded" / SIDECAR).read_text())["mix"]["episodes"]
    assert [(r["source_root"], r["source_episode"]) for r in got] == [
        (str(sessions[0].resolve()), 0) if i == 0 else (str(sessions[1].resolve()), i - 1) for i in picked]
    with pytest.raises(MixError, match="name one dataset twice"):
        MixConfig(hd_root=sessions[0], more_hd_roots=[sessions[0]], td_episodes=0, hd_episodes=1)
    with pytest.raises(MixError, match=r"is the same demonstration as HD source"):
        mix(MixConfig(td_root=None, td_episodes=0, hd_root=sessions[0], more_hd_roots=[lift_td_hd["hd_labelled"]],
                      hd_episodes=4, pick="first", output_root=tmp_path / "twice", images=False), show_progress=False)
