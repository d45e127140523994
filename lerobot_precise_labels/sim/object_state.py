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


def object_bodies(task_id: str) -> tuple[str, ...]:
    """The task's moving object bodies (its :class:`~lerobot_precise_labels.sim.tasks.TaskSpec`);
    fixed fixtures (pegs, stands) are left out."""
    from lerobot_precise_labels.sim.tasks import get_task

    bodies = get_task(task_id).object_bodies
    if not bodies:
        raise KeyError(f"task {task_id!r} declares no object bodies for observation.environment_state")
    return bodies


def has_environment_state(task_id: str | None) -> bool:
    from lerobot_precise_labels.sim.tasks import get_task

    try:
        return task_id is not None and bool(get_task(task_id).object_bodies)
    except KeyError:
        return False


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
