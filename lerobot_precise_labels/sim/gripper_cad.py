"""The painted tool's meshes, taken from robosuite's ``PandaGripper`` once and shipped as data.

The labeller registers the gripper's CAD model without loading the simulator, so it reads the
meshes from ``labelling/assets/panda_gripper_mesh.npz``. This module makes that file: it
compiles robosuite's gripper on its own with MuJoCo and writes each visual mesh's vertices in
the tool (grip-site) frame at opening 0, its faces, and finger 1's direction of travel. A test
(tests/test_labelling.py) checks that the shipped file equals what this produces.

    python -m lerobot_precise_labels.sim.gripper_cad   # rewrites the shipped file
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from lerobot_precise_labels.labelling.gripper_model import FINGER1, FINGER2, HAND, MESH_FILE


def robosuite_gripper_mesh() -> dict[str, np.ndarray]:
    """``{geom}_vertices`` (V, 3) float64 and ``{geom}_faces`` (F, 3) int32 for the hand and both
    fingers, tool frame, opening 0; ``finger1_axis`` (3,) the unit direction finger 1 moves."""
    import mujoco

    from lerobot_precise_labels.compat import robosuite_quiet

    robosuite_quiet.install()  # before robosuite's first import: its optional-package warnings
    from robosuite.models.grippers import PandaGripper

    model = mujoco.MjModel.from_xml_string(PandaGripper(idn=0).get_xml())
    data = mujoco.MjData(model)
    prefix = "gripper0_"
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, prefix + "grip_site")
    j1 = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + "finger_joint1")]
    j2 = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + "finger_joint2")]

    def posed(geom: str, q1: float, q2: float) -> tuple[np.ndarray, np.ndarray]:
        data.qpos[:] = 0
        data.qpos[j1], data.qpos[j2] = q1, q2
        mujoco.mj_forward(model, data)
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, prefix + geom)
        mid = model.geom_dataid[gid]
        v0, nv = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        f0, nf = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        world_from_geom_R = data.geom_xmat[gid].reshape(3, 3)
        world = model.mesh_vert[v0 : v0 + nv] @ world_from_geom_R.T + data.geom_xpos[gid]
        site_R, site_p = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
        return (world - site_p) @ site_R, model.mesh_face[f0 : f0 + nf]

    out: dict[str, np.ndarray] = {}
    for geom in (HAND, FINGER1, FINGER2):
        verts, faces = posed(geom, 0.0, 0.0)
        out[f"{geom}_vertices"] = np.asarray(verts, dtype=np.float64)
        out[f"{geom}_faces"] = np.asarray(faces, dtype=np.int32)
    # finger 1's direction of travel: compare a vertex at q1 = 0 and q1 = 0.01
    a0, _ = posed(FINGER1, 0.0, 0.0)
    a1, _ = posed(FINGER1, 0.01, -0.01)
    axis = (a1[0] - a0[0]) / 0.01
    out["finger1_axis"] = axis / np.linalg.norm(axis)
    return out


def write_gripper_mesh(path: Path = MESH_FILE) -> Path:
    path = Path(path)
    buf = io.BytesIO()
    np.savez_compressed(buf, **robosuite_gripper_mesh())
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)
    return path


if __name__ == "__main__":
    print(write_gripper_mesh())
