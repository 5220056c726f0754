"""View-frustum culling for MuJoCo's offscreen renders: geoms whose bounding sphere lies wholly outside a fixed
camera's frustum are left out of the scene before ``mjv_updateScene``.

Software rendering (Mesa's llvmpipe) pays for every vertex it is handed, seen or not: at 128 px a kitchen
camera's render costs almost as much at 32 px (8.2 against 10.1 ms), so its time is geometry, not pixels. With shadows, reflections and
the skybox off (``kitchen_env``), a geom outside the frustum adds no pixel, so the image (RGB, depth and
segmentation) is the same to the bit; ``tests/test_frustum_cull.py`` compares frames with and without culling
over a rollout, and ``benchmarks/sim_speed.py`` times both.

The culled geoms are moved for the one render into a geom group the render options hide, and put back after.
"""

from __future__ import annotations

import contextlib

import mujoco
import numpy as np

MARGIN_M = 0.05  # added to every bounding radius: a geom is culled only when it is this far outside


def visible_geoms(model, data, cam_id: int, aspect: float, margin: float = MARGIN_M) -> np.ndarray:
    """(ngeom,) bool: the geoms whose bounding sphere (``geom_rbound`` about ``geom_xpos``, plus ``margin``)
    reaches into fixed camera ``cam_id``'s frustum (vertical field of view ``cam_fovy``, width / height
    ``aspect``). Geoms without a bound (planes: ``geom_rbound`` 0) always count as visible."""
    pos = data.cam_xpos[cam_id]
    rot = data.cam_xmat[cam_id].reshape(3, 3)  # columns: camera x (right), y (up), z (backwards)
    rel = (data.geom_xpos - pos) @ rot
    x, y, z = rel[:, 0], rel[:, 1], -rel[:, 2]  # z: distance ahead of the camera
    r = model.geom_rbound + margin
    ty = np.tan(np.deg2rad(model.cam_fovy[cam_id]) / 2.0)
    tx = ty * aspect
    # signed distances to the four side planes through the camera (outward normals), and to the image plane
    cx, cy = 1.0 / np.sqrt(1.0 + tx * tx), 1.0 / np.sqrt(1.0 + ty * ty)
    inside = ((z > -r) & ((x - z * tx) * cx < r) & ((-x - z * tx) * cx < r)
              & ((y - z * ty) * cy < r) & ((-y - z * ty) * cy < r))
    return inside | (model.geom_rbound <= 0.0)


@contextlib.contextmanager
def geoms_hidden(model, hide: np.ndarray, vopt):
    """Within the block, the geoms where ``hide`` (ngeom,) is true sit in a geom group that ``vopt`` (the render
    options) does not draw; their groups are put back after. Without such a group nothing is hidden."""
    off = [g for g in range(len(vopt.geomgroup)) if not vopt.geomgroup[g]]
    if not off:
        yield
        return
    groups = model.geom_group.copy()
    model.geom_group[:] = np.where(hide, off[-1], groups)
    try:
        yield
    finally:
        model.geom_group[:] = groups


def install(context) -> None:
    """Wrap ``context.render`` (a robosuite ``MjRenderContext``) so that each render from a fixed camera leaves
    out the geoms outside that camera's frustum. Idempotent; free-camera renders are untouched."""
    if getattr(context, "_frustum_culled", False):
        return
    plain = context.render

    def render(width, height, camera_id=None, segmentation=False):
        model, data = context.model._model, context.data._data
        cam = camera_id if camera_id is not None else (
            context.cam.fixedcamid if context.cam.type == mujoco.mjtCamera.mjCAMERA_FIXED else -1)
        if cam is None or cam < 0:
            return plain(width, height, camera_id=camera_id, segmentation=segmentation)
        with geoms_hidden(model, ~visible_geoms(model, data, int(cam), width / height), context.vopt):
            return plain(width, height, camera_id=camera_id, segmentation=segmentation)

    context.render = render
    context._frustum_culled = True
