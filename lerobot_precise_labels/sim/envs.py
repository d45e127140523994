"""The painted gripper and the calibrated camera rig, added to any robosuite 1.5 manipulation env.

Each task module (:mod:`lerobot_precise_labels.sim.tasks`) subclasses its robosuite environment
with :class:`PreciseRigMixin` (``PreciseLift``, ``PreciseStack``, ...). robosuite's ``EnvMeta``
registers every subclass by class name, so once :mod:`lerobot_precise_labels.sim` is imported,
``robosuite.make(env_name, **env_kwargs)`` with the ``env_args`` stored in our HDF5 files
rebuilds the same scene: task, robot, painted gripper and every camera. That is the
robomimic contract, which lets robomimic's own tools read our files.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

import lerobot_precise_labels.sim.robosuite_fixes  # noqa: F401  (must precede any rendering)
from lerobot_precise_labels.sim.paint import paint_gripper_geoms
from lerobot_precise_labels.sim.rig import RigConfig
from lerobot_precise_labels.sim.start_pose import ToolPose, solve_arm_ik
from lerobot_precise_labels.tool_colour import DEFAULT_TOOL_RGBA


class PreciseRigMixin:
    """Adds ``tool_rgba`` and ``rig`` constructor arguments to a robosuite manipulation env.

    Both are plain JSON values (a list of 4 floats and a :class:`RigConfig` dict) so that
    they can be stored in ``env_args``.
    """

    def __init__(self, *args, tool_rgba=DEFAULT_TOOL_RGBA, rig: dict | None = None,
                 start_tool_pose: dict | None = None, **kwargs):
        # Set before robosuite's __init__, which builds the model through _load_model().
        # start_tool_pose: {"pos_m", "quat_wxyz"} of the grip site at the home joint
        # configuration (before robosuite's initialisation noise); None keeps the arm's own home
        self.start_tool_pose = None if start_tool_pose is None else ToolPose.from_dict(start_tool_pose)
        self._start_qpos = None
        self.tool_rgba = tuple(float(c) for c in tool_rgba)
        if len(self.tool_rgba) != 4:
            raise ValueError(f"tool_rgba must have 4 values (r, g, b, a), got {tool_rgba!r}")
        self.rig = rig if isinstance(rig, RigConfig) else RigConfig.from_dict(rig)
        self.painted_geom_names: list[str] = []
        super().__init__(*args, **kwargs)

    def _setup_references(self):
        super()._setup_references()
        if self.start_tool_pose is None:
            return
        robot = self.robots[0]
        if self._start_qpos is None:  # solved once; a hard reset rebuilds the robot with its own home
            dof = [self.sim.model.get_joint_qvel_addr(j) for j in robot.robot_joints]
            qpos0 = np.array(self.sim.data.qpos)
            for a, q in zip(robot._ref_joint_pos_indexes, robot.init_qpos, strict=False):
                qpos0[a] = q
            self._start_qpos = solve_arm_ik(self.sim.model._model, qpos0, list(robot._ref_joint_pos_indexes), dof,
                                            robot.eef_site_id["right"], self.start_tool_pose)
        robot.init_qpos = np.array(self._start_qpos)

    def _load_model(self):
        super()._load_model()
        gripper = self.robots[0].gripper["right"]
        root = self.model.worldbody.find(f".//body[@name='{gripper.root_body}']")
        if root is None:
            raise RuntimeError(f"gripper root body {gripper.root_body!r} not found in the task model")
        self.painted_geom_names = paint_gripper_geoms(root, self.tool_rgba)

        wrist = self.rig.wrist_camera
        root.append(
            ET.Element(
                "camera",
                name=wrist.name,
                mode="fixed",
                pos=" ".join(f"{v:g}" for v in wrist.pos_m),
                quat=" ".join(f"{v:g}" for v in wrist.quat_wxyz),
                fovy=f"{wrist.fovy_deg:g}",
            )
        )
        # No multisampling: with MSAA, MuJoCo's resolved depth comes from one sub-pixel sample
        # while colour is the average of all, so depth sits a fraction of a pixel off the pixel
        # centre K assumes and silhouette pixels get blended colours with unblended depth.
        visual = self.model.root.find("visual")
        if visual is None:
            visual = ET.SubElement(self.model.root, "visual")
        quality = visual.find("quality")
        if quality is None:
            quality = ET.SubElement(visual, "quality")
        quality.set("offsamples", "0")
        for cam in self.rig.reconstruction_cameras:
            self.model.worldbody.append(
                ET.Element(
                    "camera",
                    name=cam.name,
                    mode="fixed",
                    pos=" ".join(f"{v:g}" for v in cam.pos_m),
                    xyaxes=" ".join(f"{v:.6f}" for v in cam.xyaxes()),
                    fovy=f"{cam.fovy_deg:g}",
                )
            )
