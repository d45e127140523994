"""Shared scaffolding of our own table-top tasks (Coffee, Threading, Three Piece Assembly).

robosuite's task classes each repeat the same long constructor, sparse reward, table arena and
object-sensor plumbing; ours inherit it once from here. A task supplies its objects
(``_load_model`` after ``_table_arena()``), its object sensors (``_object_sensors``) and the
names of the position sensors to which a ``gripper_to_<name>`` sensor is added
(``eef_relative_objects``). Every robosuite argument passes through unchanged.
"""

from __future__ import annotations

import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.utils.observables import Observable, sensor
from robosuite.utils.transform_utils import convert_quat


class TableTaskEnv(ManipulationEnv):
    """A robosuite manipulation task on the standard table, with a sparse success reward."""

    eef_relative_objects: tuple[str, ...] = ()  # object names that get a gripper_to_<name>_pos sensor

    def __init__(self, robots, table_full_size=(0.8, 0.8, 0.05), table_friction=(1.0, 5e-3, 1e-4),
                 use_object_obs=True, reward_scale=1.0, reward_shaping=False, placement_initializer=None,
                 initialization_noise="default", **robosuite_kwargs):
        self.table_full_size = table_full_size
        self.table_friction = table_friction
        self.table_offset = np.array((0, 0, 0.8))
        self.reward_scale = reward_scale
        self.reward_shaping = reward_shaping  # accepted for robosuite compatibility; the reward is sparse
        self.use_object_obs = use_object_obs
        self.placement_initializer = placement_initializer
        super().__init__(robots=robots, initialization_noise=initialization_noise, **robosuite_kwargs)

    def reward(self, action=None):
        reward = 1.0 if self._check_success() else 0.0
        return reward * self.reward_scale if self.reward_scale is not None else reward

    def _table_arena(self) -> TableArena:
        """Place the robot at the table and build the arena (call first in ``_load_model``)."""
        xpos = self.robots[0].robot_model.base_xpos_offset["table"](self.table_full_size[0])
        self.robots[0].robot_model.set_base_xpos(xpos)
        arena = TableArena(table_full_size=self.table_full_size, table_friction=self.table_friction,
                           table_offset=self.table_offset)
        arena.set_origin([0, 0, 0])
        return arena

    # -- observables ------------------------------------------------------------------------------
    @staticmethod
    def _named_sensor(name: str, read, modality: str):
        """A robosuite sensor returning ``read()``, named after its observation key."""

        @sensor(modality=modality)
        def f(obs_cache):
            return read()

        f.__name__ = name
        return f

    def _body_pos_sensor(self, name: str, body_id: int, modality: str = "object"):
        return self._named_sensor(name, lambda: np.array(self.sim.data.body_xpos[body_id]), modality)

    def _body_quat_sensor(self, name: str, body_id: int, modality: str = "object"):
        return self._named_sensor(
            name, lambda: convert_quat(np.array(self.sim.data.body_xquat[body_id]), to="xyzw"), modality)

    def _site_pos_sensor(self, name: str, site_id: int, modality: str = "object"):
        return self._named_sensor(name, lambda: np.array(self.sim.data.site_xpos[site_id]), modality)

    def _object_sensors(self, modality: str) -> list:
        """The task's object sensors (functions named after their observation key)."""
        return []

    def _setup_observables(self):
        observables = super()._setup_observables()
        if self.use_object_obs:
            modality = "object"
            sensors = self._object_sensors(modality)
            arm_prefixes = self._get_arm_prefixes(self.robots[0], include_robot_name=False)
            full_prefixes = self._get_arm_prefixes(self.robots[0])
            for obj in self.eef_relative_objects:
                sensors += [self._get_obj_eef_sensor(full_pf, f"{obj}_pos", f"{arm_pf}gripper_to_{obj}_pos", modality)
                            for arm_pf, full_pf in zip(arm_prefixes, full_prefixes, strict=False)]
            for s in sensors:
                observables[s.__name__] = Observable(name=s.__name__, sensor=s, sampling_rate=self.control_freq)
        return observables

    def placement_samplers(self) -> list:
        """The samplers whose objects are placed at each (non-deterministic) reset: robosuite's one
        ``placement_initializer`` unless a task keeps several."""
        return [self.placement_initializer]

    @staticmethod
    def placement_joint(obj) -> str:
        """The free joint a sampled pose is written to."""
        return obj.joints[0]

    def _reset_internal(self):
        super()._reset_internal()
        if not self.deterministic_reset:
            for sampler in self.placement_samplers():
                for obj_pos, obj_quat, obj in sampler.sample().values():
                    self.sim.data.set_joint_qpos(self.placement_joint(obj),
                                                 np.concatenate([np.array(obj_pos), np.array(obj_quat)]))
