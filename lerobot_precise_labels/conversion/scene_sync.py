"""Make the replay scene match the recorded one where the state alone does not.

robosuite samples some object *sizes* when it builds a model (Lift's cube is 20-22 mm, drawn
at every hard reset), so the same ``states`` rendered in a freshly built scene would show a
differently sized cube. The recorded ``model_file`` knows the true sizes. It is not loaded as
a model (1.4-era XML does not load in robosuite 1.5, and saved XML holds absolute asset
paths of the recording machine); it is only parsed, and the size of every primitive geom
whose name exists in our scene is copied into ``sim.model.geom_size``. Robot and gripper
geoms are skipped: they are ours by construction (and renamed between robosuite versions).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

_SKIP_PREFIXES = ("robot", "gripper", "mount", "base")


def recorded_geom_sizes(model_xml: str) -> dict[str, np.ndarray]:
    if not model_xml:
        return {}
    try:
        root = ET.fromstring(model_xml)
    except ET.ParseError:
        return {}
    sizes = {}
    for geom in root.iter("geom"):
        name, size = geom.get("name"), geom.get("size")
        if name and size and not name.startswith(_SKIP_PREFIXES) and geom.get("type", "sphere") != "mesh":
            sizes[name] = np.array([float(v) for v in size.split()])
    return sizes


def apply_recorded_geom_sizes(sim, model_xml: str) -> list[str]:
    """Copy recorded primitive-geom sizes into the compiled model; returns the geoms changed."""
    model = sim.model
    changed = []
    for name, size in recorded_geom_sizes(model_xml).items():
        try:
            gid = model.geom_name2id(name)
        except ValueError:
            continue
        if gid < 0:
            continue
        current = np.array(model.geom_size[gid])
        new = current.copy()
        new[: len(size)] = size[:3]
        if not np.allclose(new, current):
            model.geom_size[gid] = new
            if int(model.geom_type[gid]) == 6:  # box: bounding sphere radius for culling
                model.geom_rbound[gid] = float(np.linalg.norm(new))
            changed.append(name)
    return changed
