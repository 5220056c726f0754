"""The robot's planar footprint and a vectorised collision check against a scene spec's fixtures.

The PandaOmron base pose (x, y, yaw) is the pose of the body ``mobilebase0_base`` (the point under the arm).
Its collision box ``pedestal_feet_col`` is centred 0.20 m behind that point with half extents 0.35 m x 0.25 m
(the reference's 0.25 x 0.35 m footprint). This check is analytic (oriented-box separating axes) and cheap;
``KitchenTaskEnv.base_pose_collides`` is the ground truth from MuJoCo contacts.
"""

from __future__ import annotations

import math

import numpy as np

from mobipi_pipeline.sim.scene_spec import SceneSpec

FOOTPRINT_OFFSET = (-0.20, 0.0)
FOOTPRINT_HALF = (0.35, 0.25)
# Above the pedestal's feet box (pedestal_feet_col, 0-0.38 m) the robot is a narrow column: the base's support
# posts and the arm's link0 (0.30-1.08 m) lie within COLUMN_AHEAD of the base point and COLUMN_HALF_WIDTH to
# either side. So what overhangs the feet box between PEDESTAL_TOP and 1.0 m (an open microwave door, a
# counter's lip, an open drawer) is no obstacle unless it reaches the column. tests/test_occupancy.py checks
# these figures against the MuJoCo model.
PEDESTAL_TOP = 0.40   # the feet box's top (0.38 m) plus 2 cm
COLUMN_AHEAD = (-0.21, 0.12)
COLUMN_HALF_WIDTH = 0.13
# The tucked arm reaches ARM_FRONT ahead of the base point (above counter height): the floor check uses the
# footprint stretched to it, so the arm never ends up in a wall.
ARM_FRONT = 0.45
# The tucked arm's lowest collision geom ahead of the base box (the gripper fingers, 1.266 m above the floor at
# every reset) less 2 cm: what stands lower there (a countertop microwave's top at 1.19-1.22 m) passes under
# it. tests/test_occupancy.py checks both figures against the MuJoCo model.
ARM_Z_MIN = 1.245
BASE_KINDS = ("counter", "door_cabinet", "drawer_cabinet", "sink", "stove")
COUNTER_OVERHANG = 0.03
DOOR_THICKNESS = 0.02


def initial_fixture_state(spec: SceneSpec, task: str | None, fraction: float = 1.0) -> dict[str, float]:
    """Joint values of a task's initial state with its target opened to ``fraction`` (others closed)."""
    state: dict[str, float] = {}
    if task in ("close_door", "close_drawer"):
        f = spec.fixture(spec.targets[task])
        j = f.joint("door" if task == "close_door" else "drawer")
        state[j.name] = j.value_at(fraction)
    return state


def tasks_fixture_state(spec: SceneSpec, tasks, fraction: float = 0.95) -> dict[str, float]:
    """The room as the tasks' episodes find it: each task's target opened to ``fraction`` (the middle of the
    90-100 % its episodes start at), all else closed; several tasks' states together (one scan serves them)."""
    state: dict[str, float] = {}
    for task in tasks:
        if task in spec.targets:
            state.update(initial_fixture_state(spec, task, fraction))
    return state


def _rect(origin_xy, yaw, lc, lh, lyaw=0.0):
    c, s = math.cos(yaw), math.sin(yaw)
    cx = origin_xy[0] + c * lc[0] - s * lc[1]
    cy = origin_xy[1] + s * lc[0] + c * lc[1]
    return (cx, cy, lh[0], lh[1], yaw + lyaw)


def _door_rect(o, yaw, hinge_x, width, q, left: bool):
    """Rectangle of a door of ``width`` hinged at local (hinge_x, 0), opened by angle q towards -y."""
    sign = -1.0 if left else 1.0
    ddir = np.array([-sign * math.cos(q), -math.sin(q)])
    centre = np.array([hinge_x, -DOOR_THICKNESS / 2]) + ddir * width / 2
    lyaw = math.atan2(ddir[1], ddir[0])
    return _rect(o, yaw, tuple(centre), (width / 2, DOOR_THICKNESS / 2 + 0.01), lyaw)


def obstacle_rects(spec: SceneSpec, fixture_state: dict[str, float] | None = None) -> np.ndarray:
    """Floor-level obstacles as oriented rectangles, array (M, 5) of (cx, cy, half_x, half_y, yaw)."""
    fixture_state = fixture_state or {}
    rects = []
    for f in spec.fixtures:
        o = (f.x, f.y)
        if f.kind == "microwave":
            # an open microwave door hangs at counter height over the floor in front of the counter, where the
            # robot's arm mount passes: treat it as a floor obstacle too
            q = fixture_state.get(f.joint("door").name)
            if q is not None and abs(f.joint("door").normalised(q)) >= 0.02:
                from mobipi_pipeline.sim.mjcf import microwave_door_width

                rects.append(_door_rect(o, f.yaw, -f.width / 2, microwave_door_width(f), q, left=True))
            continue
        if f.kind not in BASE_KINDS:
            continue
        d = f.depth + COUNTER_OVERHANG
        rects.append(_rect(o, f.yaw, (0.0, f.depth - d / 2), (f.width / 2, d / 2)))
        for j in f.joints:
            q = fixture_state.get(j.name)
            if q is None or abs(j.normalised(q)) < 0.02:
                continue
            if j.name.endswith("__drawer"):
                rects.append(_rect(o, f.yaw, (0.0, -q / 2), ((f.width - 0.02) / 2, q / 2)))
            elif j.name.endswith("__door"):
                left = f.params.get("hinge", "left") == "left"
                hx = (-1.0 if left else 1.0) * (f.width / 2 - 0.005)
                rects.append(_door_rect(o, f.yaw, hx, f.width - 0.01, q, left))
    return np.asarray(rects, dtype=float).reshape(-1, 5)


def footprint_rects(poses: np.ndarray) -> np.ndarray:
    """Footprint rectangles (N, 5) of base poses (N, 3)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    ox, oy = FOOTPRINT_OFFSET
    cx = poses[:, 0] + c * ox - s * oy
    cy = poses[:, 1] + s * ox + c * oy
    return np.stack([cx, cy, np.full_like(cx, FOOTPRINT_HALF[0]), np.full_like(cx, FOOTPRINT_HALF[1]), poses[:, 2]], 1)


def rects_overlap(a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Pairwise overlap of oriented rectangles a (N, 5) and b (M, 5) -> bool (N, M); ``margin`` inflates a."""
    a = a[:, None, :]
    b = b[None, :, :]
    axes = []
    for r in (a, b):
        axes.append(np.stack([np.cos(r[..., 4]), np.sin(r[..., 4])], -1))
        axes.append(np.stack([-np.sin(r[..., 4]), np.cos(r[..., 4])], -1))
    ax_a, ay_a, ax_b, ay_b = axes
    delta = np.stack([b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]], -1)
    overlap = np.ones(np.broadcast_shapes(a.shape[:-1], b.shape[:-1]), dtype=bool)
    for u in (ax_a, ay_a, ax_b, ay_b):
        ra = (a[..., 2] + margin) * np.abs((u * ax_a).sum(-1)) + (a[..., 3] + margin) * np.abs((u * ay_a).sum(-1))
        rb = b[..., 2] * np.abs((u * ax_b).sum(-1)) + b[..., 3] * np.abs((u * ay_b).sum(-1))
        overlap &= np.abs((u * delta).sum(-1)) <= ra + rb
    return overlap


def rect_corners(r: np.ndarray) -> np.ndarray:
    """Corners (N, 4, 2) of rectangles (N, 5)."""
    c, s = np.cos(r[:, 4]), np.sin(r[:, 4])
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=float)
    lx = signs[None, :, 0] * r[:, None, 2]
    ly = signs[None, :, 1] * r[:, None, 3]
    x = r[:, None, 0] + c[:, None] * lx - s[:, None] * ly
    y = r[:, None, 1] + s[:, None] * lx + c[:, None] * ly
    return np.stack([x, y], -1)


def inside_floor(spec: SceneSpec, poses: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether each pose's footprint (stretched to the arm's reach) lies ``margin`` inside the floor rectangle."""
    r = footprint_rects(poses)
    back = FOOTPRINT_OFFSET[0] - FOOTPRINT_HALF[0]
    half_x = (ARM_FRONT - back) / 2
    shift = back + half_x - FOOTPRINT_OFFSET[0]
    r[:, 0] += np.cos(r[:, 4]) * shift
    r[:, 1] += np.sin(r[:, 4]) * shift
    r[:, 2] = half_x
    corners = rect_corners(r)
    x, y = corners[..., 0], corners[..., 1]
    return ((x >= margin) & (x <= spec.width - margin) & (y >= margin) & (y <= spec.depth - margin)).all(-1)


def footprint_free(spec: SceneSpec, poses: np.ndarray, fixture_state: dict[str, float] | None = None,
                   margin: float = 0.0, obstacles: np.ndarray | None = None) -> np.ndarray:
    """Vectorised: footprint inside the floor and overlapping no fixture, for base poses (N, 3) -> bool (N,)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    obstacles = obstacle_rects(spec, fixture_state) if obstacles is None else obstacles
    free = inside_floor(spec, poses, margin)
    if len(obstacles):
        free &= ~rects_overlap(footprint_rects(poses), obstacles, margin).any(1)
    return free


def sweep_free(spec: SceneSpec, starts: np.ndarray, goal, step: float = 0.05,
               fixture_state: dict[str, float] | None = None, margin: float = 0.0) -> np.ndarray:
    """Whether the footprint stays free along the straight sweep from each start pose to ``goal`` (x, y, yaw).

    Position moves on the straight segment, heading turns the short way, both linearly; checked every ``step``.
    """
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    goal_xy = goal
    dyaw = (goal[2] - starts[:, 2] + math.pi) % (2 * math.pi) - math.pi
    obstacles = obstacle_rects(spec, fixture_state)
    dist = np.hypot(goal_xy[0] - starts[:, 0], goal_xy[1] - starts[:, 1])
    n = max(int(np.ceil(dist.max() / step)) if len(dist) else 1, 1)
    ok = np.ones(len(starts), dtype=bool)
    for k in range(n + 1):
        t = k / n
        p = starts.copy()
        p[:, 0] += t * (goal_xy[0] - starts[:, 0])
        p[:, 1] += t * (goal_xy[1] - starts[:, 1])
        p[:, 2] += t * dyaw
        ok &= footprint_free(spec, p, fixture_state, margin, obstacles)
    return ok
