"""The task objects' poses as one vector: ``observation.environment_state`` of low-dim policies.

Image policies read the cameras; the low-dimensional variant (cheap enough to train on a CPU)
reads the moving objects' world poses instead: for each object body, position (m) and
orientation as 6D rotation (the layout is :data:`~lerobot_precise_labels.contract.OBJECT_POSE_NAMES`,
which says why not a quaternion). The converter stores it
from the replayed simulator state and the rollout env computes it the same way, so a policy
trained on either embodiment sees the same numbers at test time. It describes the scene, not
the arm, so it is identical for TD (Panda) and HD (iiwa) episodes of one scene.
"""

from __future__ import annotations

import numpy as np

from lerobot_precise_labels import contract
from lerobot_precise_labels.geometry import rot6d_from_matrix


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
    return contract.environment_state_names(object_bodies(task_id))


def environment_state_dim(task_id: str) -> int:
    """Length of the task's ``observation.environment_state``."""
    return contract.OBJECT_POSE_DIM * len(object_bodies(task_id))


def environment_state(sim, task_id: str) -> np.ndarray:
    """(:func:`environment_state_dim`,) float32 from a robosuite ``MjSim`` after ``forward()``."""
    parts = []
    for body in object_bodies(task_id):
        bid = sim.model.body_name2id(body)
        rot = np.asarray(sim.data.xmat[bid], dtype=np.float64).reshape(3, 3)
        parts.append(np.concatenate([sim.data.xpos[bid], rot6d_from_matrix(rot)]))
    return np.concatenate(parts).astype(np.float32)
