"""Grid path planning for the base on the scan's occupancy map (shortest paths by ``networkx`` A*).

The base is holonomic. A plan keeps one heading while it translates, turns in place once at a pre-goal point
(``approach`` metres behind the goal along its heading, in open floor) and then drives straight onto the goal,
so the footprint check (``OccupancyGrid.is_free``, the same one K_col uses) is exact along the whole plan.
The final approach checks the base box only (see ``plan_path``); the floor rectangle covers the start's
footprint. The translate-then-turn order is tried with the start heading and with the goal heading (turning at the
start); approach distances are tried from long to short. No free plan -> ``Unreachable``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobipi_pipeline.sim.geometry import wrap_angle

APPROACHES = (0.6, 0.45, 0.3, 0.15, 0.0)


class Unreachable(Exception):
    """No collision-free plan on the grid between the two poses."""


@dataclass
class Plan:
    waypoints: np.ndarray    # (K, 3) poses to drive through, the last one the goal
    length: float            # metres of translation
    turns: float             # radians of rotation


def _segment_free(occ, a, b, yaw, margin, step=0.03, arm: bool = True) -> bool:
    n = max(2, int(np.ceil(np.linalg.norm(np.asarray(b) - np.asarray(a)) / step)) + 1)
    t = np.linspace(0, 1, n)[:, None]
    p = np.asarray(a)[None] * (1 - t) + np.asarray(b)[None] * t
    return bool(occ.is_free(p[:, 0], p[:, 1], np.full(n, yaw), margin=margin, arm=arm).all())


def _turn_free(occ, xy, yaw0, yaw1, margin) -> bool:
    d = float(wrap_angle(yaw1 - yaw0))
    yaws = yaw0 + np.linspace(0, d, max(2, int(abs(d) / 0.05) + 1))
    return bool(occ.is_free(np.full(len(yaws), xy[0]), np.full(len(yaws), xy[1]), yaws, margin=margin).all())


def _grid_path(occ, a, b, yaw, margin, cell: float):
    import networkx as nx

    x0, y0, x1, y1 = occ.floor
    xs = np.arange(x0 + cell / 2, x1, cell)
    ys = np.arange(y0 + cell / 2, y1, cell)
    X, Y = np.meshgrid(xs, ys)
    free = occ.is_free(X, Y, np.full(X.shape, yaw), margin=margin)
    ia = (int(np.clip(round((a[1] - ys[0]) / cell), 0, len(ys) - 1)), int(np.clip(round((a[0] - xs[0]) / cell), 0, len(xs) - 1)))
    ib = (int(np.clip(round((b[1] - ys[0]) / cell), 0, len(ys) - 1)), int(np.clip(round((b[0] - xs[0]) / cell), 0, len(xs) - 1)))
    free[ia] = free[ib] = True  # the exact endpoints are checked separately
    G = nx.grid_2d_graph(*free.shape)
    G.remove_nodes_from([tuple(n) for n in np.argwhere(~free)])
    diag = [((i, j), (i + 1, j + dj)) for i, j in zip(*np.nonzero(free[:-1])) for dj in (-1, 1)
            if 0 <= j + dj < free.shape[1] and free[i + 1, j + dj] and free[i, j + dj] and free[i + 1, j]]
    nx.set_edge_attributes(G, 1.0, "w")
    G.add_edges_from(diag, w=float(np.sqrt(2)))
    try:
        nodes = nx.astar_path(G, ia, ib, heuristic=lambda u, v: float(np.hypot(u[0] - v[0], u[1] - v[1])), weight="w")
    except (nx.NetworkXNoPath, nx.NodeNotFound):
        return None
    pts = [np.asarray(a[:2], float)] + [np.array([xs[j], ys[i]]) for i, j in nodes[1:-1]] + [np.asarray(b[:2], float)]
    return _shortcut(occ, pts, yaw, margin)


def _shortcut(occ, pts, yaw, margin):
    """Drop waypoints while the straight segment between the kept ones stays free (line-of-sight smoothing)."""
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not _segment_free(occ, pts[i], pts[j], yaw, margin):
            j -= 1
        out.append(pts[j])
        i = j
    return out


def plan_path(occ, start, goal, margin: float = -0.05, cell: float = 0.05) -> Plan:
    """A collision-free plan from ``start`` to ``goal`` (x, y, yaw) on the occupancy grid, or ``Unreachable``."""
    start, goal = np.asarray(start, float)[:3], np.asarray(goal, float)[:3]
    # The robot stands on floor at its start, though the scan may not have seen that floor (a scan that faces
    # the fixtures leaves the far side of the room out of the floor rectangle)
    occ = occ.with_floor_under(start)
    # The final straight approach checks the base box only: the grid's arm box (tucked arm, ARM_Z_MIN-1.6 m) is
    # conservative next to countertop appliances, and the simulator records any real contact anyway.
    if not occ.is_free(goal[0], goal[1], goal[2], margin=margin, arm=False):
        raise Unreachable(f"goal pose {np.round(goal, 3).tolist()} collides on the occupancy grid")
    fwd = np.array([np.cos(goal[2]), np.sin(goal[2])])
    for approach in APPROACHES:
        pre = goal[:2] - approach * fwd
        if not _segment_free(occ, pre, goal[:2], goal[2], margin, arm=False):
            continue
        if approach > 0 and not occ.is_free(pre[0], pre[1], goal[2], margin=margin):
            continue
        for travel_yaw in (start[2], goal[2]):
            if travel_yaw == goal[2] and not _turn_free(occ, start[:2], start[2], goal[2], margin):
                continue
            if travel_yaw == start[2] and not _turn_free(occ, pre, start[2], goal[2], margin):
                continue
            pts = _grid_path(occ, start[:2], pre, travel_yaw, margin, cell)
            if pts is None:
                continue
            way = [np.r_[start[:2], travel_yaw]] + [np.r_[p, travel_yaw] for p in pts[1:]]
            way.append(np.r_[pre, goal[2]])
            if approach > 0:
                way.append(goal.copy())
            W = np.asarray(way)
            length = float(np.linalg.norm(np.diff(W[:, :2], axis=0), axis=1).sum())
            turns = float(abs(wrap_angle(travel_yaw - start[2])) + abs(wrap_angle(goal[2] - travel_yaw)))
            return Plan(W, length, turns)
    raise Unreachable(f"no free path from {np.round(start, 3).tolist()} to {np.round(goal, 3).tolist()}")
