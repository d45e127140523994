"""Work-arounds for robosuite 1.5.2 rendering bugs that silently corrupt images.

robosuite's ``MjRenderContext.__del__`` frees its MuJoCo GPU resources (``MjrContext.free``)
without first binding its own GL context. When a context dies by garbage collection (after
a hard reset rebuilt the sim, or after ``env.close()``) while another scene's context is
current, it deletes *that* scene's textures and buffers: every later render of the other
scene comes out wrong (measured: a gripper seen as 300 pixels became 2). Binding the dying
context before freeing fixes it. Installed once, on import of the simulation package.
"""

from __future__ import annotations

from robosuite.utils.binding_utils import MjRenderContext

_original_del = MjRenderContext.__del__


def _del_with_own_context(self):
    try:
        self.gl_ctx.make_current()
    except Exception:  # already freed, or no GL at all
        pass
    _original_del(self)


if getattr(MjRenderContext.__del__, "__name__", "") != _del_with_own_context.__name__:
    MjRenderContext.__del__ = _del_with_own_context
