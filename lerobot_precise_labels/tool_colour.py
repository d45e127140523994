"""The tool's paint colour and the HSV range that segments it (no simulator needed).

The default colour is a saturated magenta. Every scene of the supported tasks was checked
against it with :func:`lerobot_precise_labels.sim.colour_check.check_tool_colour_unique`:
robosuite's Stack uses a pure-green cube and a red cube, NutAssembly brass and steel, the
arms are white/grey (Panda) and grey/orange (IIWA), so a green tool would clash while
magenta (hue 300 deg) clashes with nothing.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

DEFAULT_TOOL_RGBA: tuple[float, float, float, float] = (1.0, 0.0, 1.0, 1.0)


@dataclass
class HsvColourRange:
    """A colour range in HSV, the space in which shading changes value but hardly hue.

    Hue is in degrees (wraps at 360), saturation and value in [0, 1].
    """

    hue_centre_deg: float
    hue_tolerance_deg: float = 20.0
    min_saturation: float = 0.45
    min_value: float = 0.15

    @classmethod
    def around_rgba(cls, rgba, **kwargs) -> HsvColourRange:
        h, _, _ = colorsys.rgb_to_hsv(*[float(c) for c in rgba[:3]])
        return cls(hue_centre_deg=h * 360.0, **kwargs)

    def contains(self, rgb_uint8: np.ndarray) -> np.ndarray:
        """Boolean mask of the pixels (..., 3 uint8) that fall inside this range.

        Most pixels of a scene are far from saturated; a cheap integer test on the channels'
        max and min (a superset of the saturation and value thresholds) picks the candidates,
        and only those are converted to HSV: the same mask as converting every pixel, about
        ten times faster on a 256 px view.
        """
        rgb = np.asarray(rgb_uint8)
        r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
        cmax = np.maximum(np.maximum(r, g), b)
        cmin = np.minimum(np.minimum(r, g), b)
        delta = cmax.astype(np.int16) - cmin
        # value >= min_value and delta / cmax >= min_saturation, loosened by one count
        candidate = (cmax >= int(self.min_value * 255.0) - 1) & (delta + 1 >= self.min_saturation * cmax)
        mask = np.zeros(rgb.shape[:-1], dtype=bool)
        flat = np.flatnonzero(candidate)
        if len(flat):
            hue_deg, sat, val = rgb_to_hsv(rgb.reshape(-1, 3)[flat])
            dh = np.abs((hue_deg - self.hue_centre_deg + 180.0) % 360.0 - 180.0)
            mask.reshape(-1)[flat] = (dh <= self.hue_tolerance_deg) & (sat >= self.min_saturation) & (val >= self.min_value)
        return mask


def rgb_to_hsv(rgb_uint8: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised RGB (uint8) -> (hue in degrees, saturation, value)."""
    rgb = np.asarray(rgb_uint8, dtype=np.float32) / 255.0
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    cmax = rgb.max(axis=-1)
    cmin = rgb.min(axis=-1)
    delta = cmax - cmin
    safe = np.where(delta > 0, delta, 1.0)
    hue = np.where(
        cmax == r,
        ((g - b) / safe) % 6.0,
        np.where(cmax == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0),
    )
    hue_deg = np.where(delta > 0, hue * 60.0, 0.0)
    sat = np.where(cmax > 0, delta / np.where(cmax > 0, cmax, 1.0), 0.0)
    return hue_deg, sat, cmax
