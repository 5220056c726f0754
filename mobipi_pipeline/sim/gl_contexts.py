"""robosuite's offscreen render contexts, each made current for its own GL work.

robosuite makes an env's GL context current once, when it creates it. With more than one env in a process
that breaks in two ways, both measured on Mesa EGL (``tests/test_kitchen_env.py``):

- an env built beside a live one leaves its own context current, so the live env's renders draw into the
  other's context;
- a context's ``__del__`` frees its MuJoCo GL objects (textures, offscreen buffers) in whatever context is
  current, which is another env's: closing one env left the live env's images near-black (mean difference 100
  of 255) and its target "not visible" at its own training pose.

``install()`` makes a context current before each render (robosuite's camera observations go through the
same ``render``) and before it frees itself. It patches robosuite's class, once, so it holds for every env in
the process, and costs one ``eglMakeCurrent`` per render.

EGL also lets a context be current in one thread at a time: another thread's ``eglMakeCurrent`` on it fails
with ``EGL_BAD_ACCESS``. ``release_current()`` unbinds this thread's context, for renderers that are used from
more than one thread (``score.renderers.SimRenderer``).
"""

from __future__ import annotations

import os

from robosuite.utils.binding_utils import MjRenderContext

_FLAG = "_mobipi_own_context"


def install() -> None:
    if getattr(MjRenderContext, _FLAG, False):
        return
    render, free = MjRenderContext.render, MjRenderContext.__del__

    def render_in_own_context(self, *args, **kwargs):
        self.gl_ctx.make_current()
        return render(self, *args, **kwargs)

    def free_in_own_context(self):
        try:
            self.gl_ctx.make_current()
        except Exception:  # a context that is gone already: robosuite's own free copes with that
            pass
        free(self)

    MjRenderContext.render = render_in_own_context
    MjRenderContext.__del__ = free_in_own_context
    setattr(MjRenderContext, _FLAG, True)


def release_current() -> None:
    """Unbind the EGL context current in this thread, so that another thread may make it current (other GL
    back-ends: nothing to do)."""
    if os.environ.get("MUJOCO_GL", "").lower() != "egl":
        return
    from robosuite.renderers.context import egl_context

    if egl_context.EGL_DISPLAY is not None:
        EGL = egl_context.EGL
        EGL.eglMakeCurrent(egl_context.EGL_DISPLAY, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
