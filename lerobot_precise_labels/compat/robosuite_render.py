"""robosuite 1.5.2's offscreen renderer, made safe for several scenes in one process.

- robosuite's offscreen renderer does not re-bind its GL context before drawing; with two
  scenes alive in one process the second would draw with the first one's context.
- A render context dropped by a hard reset is freed by the garbage collector whenever it runs,
  and its ``free()`` calls ``eglReleaseThread``, which unbinds whatever context is current: if
  that happens between binding and reading pixels the image is garbage. The collector is
  therefore paused for the duration of the render.
- Mirror reflections (the arena's glossy table and floor) are switched off: a real RGB-D camera
  does not see the tool mirrored in a matte table, a reflection would put tool-coloured pixels
  where there is no tool, and the extra pass costs about a quarter of the render time on CPU.

Hooked internals (tests/test_compat.py checks them): ``MjSim._render_context_offscreen`` and
its ``gl_ctx.make_current()`` and ``scn`` (``robosuite/utils/binding_utils.py``).
"""

from __future__ import annotations

import gc
from contextlib import contextmanager

CHECKED_ROBOSUITE_VERSIONS = ("1.5.2",)
CONTEXT_ATTRIBUTE = "_render_context_offscreen"  # MjSim's offscreen MjRenderContext


@contextmanager
def bound_render_context(sim):
    """Bind this sim's GL context, with the rig's render options, for one render."""
    import mujoco

    ctx = getattr(sim, CONTEXT_ATTRIBUTE)
    if ctx is None:
        raise RuntimeError("this scene was built without an offscreen renderer (make_env(..., render=True))")
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        ctx.gl_ctx.make_current()
        ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        yield
    finally:
        if was_enabled:
            gc.enable()
