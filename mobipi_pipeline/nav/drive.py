"""Drive the simulated base along a plan with its velocity controller (PandaOmron's mobile-base joint
velocities), then hand over to the arm. Records the reached pose, steps and any contact of the robot with the
kitchen on the way.

robosuite's ``MobileBaseJointVelocityController`` rotates the commanded (forward, side) velocity by the base's
yaw, but our base joints are world-aligned slides, so a world velocity ``v`` is commanded as ``R(yaw) v``
(measured: the mapping is ``R(-yaw)`` from action to world velocity).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mobipi_pipeline.sim.geometry import wrap_angle

V_MAX = 0.64     # m/s at a unit action (measured)
W_MAX = 1.3      # rad/s at a unit action (measured)
V_MIN = 0.25     # m/s: smaller commands barely move the base from rest (measured: 0.08 m/s -> 2.5 mm/s)


@dataclass
class DriveResult:
    reached: np.ndarray
    steps: int
    collided: bool
    position_error: float
    yaw_error: float
    contacts: list = field(default_factory=list)


def base_action(env, v_world: np.ndarray, w: float) -> np.ndarray:
    yaw = env.base_pose()[2]
    c, s = np.cos(yaw), np.sin(yaw)
    a = np.zeros(env.action_dim)
    i0, i1 = env.robots[0].composite_controller._action_split_indexes["base"]
    a[i0:i1] = np.clip([(c * v_world[0] - s * v_world[1]) / V_MAX, (s * v_world[0] + c * v_world[1]) / V_MAX, w / W_MAX],
                       -1, 1)
    a[-1] = 1.0  # base mode
    return a


def drive(env, waypoints, pos_tol: float = 0.015, yaw_tol: float = 0.02, max_steps: int = 600,
          speed: float = 0.5, contact_tol: float = 1e-3, on_step=None) -> DriveResult:
    """Follow ``waypoints`` (K, 3); each is reached within the tolerances before the next starts.
    ``on_step(action)`` is called after every step with the full action taken (demo recording)."""
    steps, contacts = 0, []

    def step(a):
        env.step(a)
        if on_step is not None:
            on_step(a)

    for k, wp in enumerate(np.asarray(waypoints, float)):
        last = k == len(waypoints) - 1
        tol_p = pos_tol if last else 3 * pos_tol
        while steps < max_steps:
            p = env.base_pose()
            d = wp[:2] - p[:2]
            dyaw = float(wrap_angle(wp[2] - p[2]))
            if np.linalg.norm(d) < tol_p and abs(dyaw) < (yaw_tol if last else 3 * yaw_tol):
                break
            n = float(np.linalg.norm(d))
            # the base sticks below ~0.15 m/s commanded (friction): never command less than V_MIN while moving
            v = d / max(n, 1e-9) * min(speed, max(3.0 * n, V_MIN)) if n > 0.5 * pos_tol else np.zeros(2)
            w = float(np.sign(dyaw) * min(1.2, max(3.0 * abs(dyaw), 0.08))) if abs(dyaw) > 0.3 * yaw_tol else 0.0
            step(base_action(env, v, w))
            steps += 1
            for g1, g2, dist in env.robot_contacts():
                if dist < -contact_tol:
                    contacts.append((steps, g1, g2, round(float(dist), 4)))
    # settle: zero velocity for a few steps so the arm starts from rest
    for _ in range(5):
        step(base_action(env, np.zeros(2), 0.0))
    p = env.base_pose()
    goal = np.asarray(waypoints[-1], float)
    return DriveResult(p, steps, bool(contacts), float(np.linalg.norm(p[:2] - goal[:2])),
                       float(abs(wrap_angle(p[2] - goal[2]))), contacts[:20])


@dataclass
class NavOutcome:
    """A planned drive: ``unreachable`` (with ``error``) when no path exists, else the plan's length and the
    drive's result."""
    unreachable: bool
    plan_length: float = 0.0
    drive: DriveResult | None = None
    error: str = ""


def plan_and_drive(env, occupancy_npz, start, goal, on_step=None) -> NavOutcome:
    """Plan on the occupancy grid (cached by path) from ``start`` to ``goal`` and drive there; used by the
    benchmark's episodes and the mobile demos (which record each step through ``on_step``)."""
    from mobipi_pipeline.nav.planner import Unreachable, plan_path
    from mobipi_pipeline.scans.occupancy import load_occupancy_cached

    try:
        plan = plan_path(load_occupancy_cached(str(occupancy_npz)), np.asarray(start, float), np.asarray(goal, float))
    except Unreachable as e:
        return NavOutcome(unreachable=True, error=str(e))
    return NavOutcome(unreachable=False, plan_length=plan.length, drive=drive(env, plan.waypoints, on_step=on_step))
