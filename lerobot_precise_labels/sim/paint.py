"""Painting the simulated tool: one flat colour on the Panda gripper's visual geoms.

The colour and its segmentation range live in :mod:`lerobot_precise_labels.tool_colour`
(the labeller uses them without the simulator).
"""

from __future__ import annotations


def paint_gripper_geoms(gripper_root_body, rgba) -> list[str]:
    """Set ``rgba`` on every visual (group 1) geom under the gripper's root body element.

    Materials are removed so the flat colour is what the camera sees. Done on the MJCF tree
    before compilation, so it survives robosuite's hard resets (which recompile the model),
    unlike a change of ``sim.model.geom_rgba``. Returns the painted geom names.
    """
    rgba_str = " ".join(f"{float(c):g}" for c in rgba)
    painted = []
    for geom in gripper_root_body.iter("geom"):
        if geom.get("group") == "1":
            geom.set("rgba", rgba_str)
            geom.attrib.pop("material", None)
            painted.append(geom.get("name"))
    if not painted:
        raise RuntimeError("no visual geoms found under the gripper body; cannot paint the tool")
    return painted
