"""The task objects' poses as one vector: ``observation.environment_state`` of low-dim policies.

Image policies read the cameras; the low-dimensional variant (cheap enough to train on a CPU)
reads the moving objects' world poses instead: for each object body, position (m) and
orientation as a unit quaternion (w, x, y, z, sign fixed so w >= 0). The converter stores it
from the replayed simulator state and the rollout env computes it the same way, so a policy
trained on either embodiment sees the same numbers at test time. It describes the scene, not
the arm, so it is identical for TD (Panda) and HD (iiwa) episodes of one scene.
"""

from __future__ import annotations

import numpy as np

# moving objects per task (robosuite body names); fixed fixtures (pegs, stands) are left out
OBJECT_BODIES: dict[str, tuple[str, ...]] = {
    "lift": ("cube_main",),
    "stack": ("cubeA_main", "cubeB_main"),
    "square": ("SquareNut_main",),
    "threading_d0": ("needle_root",),
    # the machine moves between episodes (D1) and the lid's pose carries its hinge angle
    "coffee_d1": ("pod_main", "coffee_machine_main", "coffee_machine_lid"),
    "coffee_d0": ("pod_main", "coffee_machine_main", "coffee_machine_lid"),
    "three_piece_assembly_d0": ("piece1_root", "piece2_root"),
}


def object_bodies(task_id: str) -> tuple[str, ...]:
    if task_id not in OBJECT_BODIES:
        raise KeyError(f"task {task_id!r} has no object list for observation.environment_state; "
                       f"known: {', '.join(OBJECT_BODIES)}")
    return OBJECT_BODIES[task_id]


def environment_state_names(task_id: str) -> list[str]:
    return [f"{body}.{c}" for body in object_bodies(task_id) for c in ("x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")]


def environment_state(sim, task_id: str) -> np.ndarray:
    """(7 * objects,) float32 from a robosuite ``MjSim`` after ``forward()``."""
    parts = []
    for body in object_bodies(task_id):
        bid = sim.model.body_name2id(body)
        quat = np.array(sim.data.xquat[bid], dtype=np.float64)
        quat = quat if quat[0] >= 0 else -quat
        parts.append(np.concatenate([sim.data.xpos[bid], quat]))
    return np.concatenate(parts).astype(np.float32)
