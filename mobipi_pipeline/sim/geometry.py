"""Small planar and 3-D geometry helpers (yaw rotations, quaternions, look-at frames).

Quaternions are MuJoCo's (w, x, y, z) order throughout.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a):
    """Wrap angles (scalar or array) to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def rot2(yaw: float) -> np.ndarray:
    """2x2 rotation matrix of a yaw angle."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) quaternion of a rotation by ``yaw`` about +z."""
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def local_to_world_xy(origin_xy, yaw: float, local_xy) -> np.ndarray:
    """Map points given in a planar frame (origin, yaw) to world xy. ``local_xy``: (..., 2)."""
    local_xy = np.asarray(local_xy, dtype=float)
    return np.asarray(origin_xy, dtype=float) + local_xy @ rot2(yaw).T


def world_to_local_xy(origin_xy, yaw: float, world_xy) -> np.ndarray:
    """Inverse of :func:`local_to_world_xy`."""
    world_xy = np.asarray(world_xy, dtype=float)
    return (world_xy - np.asarray(origin_xy, dtype=float)) @ rot2(yaw)


def mat_to_quat(m: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z) quaternion of a 3x3 rotation matrix (robust branch on the trace)."""
    m = np.asarray(m, dtype=float)
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([w, x, y, z])
    q /= np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return tuple(float(v) for v in q)


def quat_to_mat(q) -> np.ndarray:
    """3x3 rotation matrix of a unit (w, x, y, z) quaternion."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


# The end effector's orientation at the arm's reset (gripper pointing down), as (x, y, z, w) in the base frame.
# Recorded quaternions follow mat_to_quat's w >= 0 convention, and this gripper works at w ~ 0, so x and y
# change sign whenever w crosses zero: ~30 times a demo, a jump of ~1.4 in two inputs for no change of pose.
# Policy inputs (policies.data.lowdim_vector) and the LeRobot export take instead the sign that puts the
# quaternion on this reference's hemisphere, continuous for every orientation within 180 degrees of the reset.
QUAT_REFERENCE_XYZW = np.array([-np.sqrt(0.5), -np.sqrt(0.5), 0.0, 0.0], np.float32)


def hemisphere_quat(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw quaternions, each negated where it lies opposite ``QUAT_REFERENCE_XYZW`` (same rotations)."""
    q = np.asarray(q, np.float32)
    return np.where((q @ QUAT_REFERENCE_XYZW)[..., None] < 0, -q, q)


def camera_look_quat(forward, up=(0.0, 0.0, 1.0)) -> tuple[float, float, float, float]:
    """Quaternion of a MuJoCo camera frame that looks along ``forward`` with image-up close to ``up``.

    MuJoCo cameras look along their local -z with +y up in the image and +x to the right.
    """
    f = np.asarray(forward, dtype=float)
    f = f / np.linalg.norm(f)
    u = np.asarray(up, dtype=float)
    x = np.cross(f, u)
    if np.linalg.norm(x) < 1e-8:  # looking straight along up: pick any right vector
        x = np.cross(f, np.array([1.0, 0.0, 0.0]))
        if np.linalg.norm(x) < 1e-8:
            x = np.cross(f, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    m = np.stack([x, y, -f], axis=1)
    return mat_to_quat(m)


def fmt(values, nd: int = 5) -> str:
    """Format numbers for MJCF attributes deterministically (fixed rounding, no '-0')."""
    out = []
    for v in np.atleast_1d(np.asarray(values, dtype=float)):
        r = round(float(v), nd)
        if r == 0:
            r = 0.0
        s = f"{r:.{nd}f}".rstrip("0").rstrip(".")
        out.append(s if s not in ("", "-") else "0")
    return " ".join(out)
