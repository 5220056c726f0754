"""A scripted waypoint expert for the five tasks, defined in the target fixture's frame.

These are *scripted* source demonstrations (no human teleoperation): each task is a short list of waypoints
(approach, contact, push/turn/press, retreat) given in the target fixture's module frame (x, y) with world
height z, tracked through the 7-D arm interface (OSC pose delta in the base frame + gripper) from the base pose
the env was reset to. Orientation is held at the reset orientation (gripper pointing down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mobipi_pipeline.demos.frames import drawer_push_x
from mobipi_pipeline.sim.geometry import local_to_world_xy, rot2
from mobipi_pipeline.sim.layout import COUNTER_HEIGHT
from mobipi_pipeline.sim.scene_spec import SceneSpec

POS_SCALE = 0.05   # metres per unit of arm action (OSC output_max)
ROT_SCALE = 0.5    # radians per unit of arm action
OPEN, CLOSED = -1.0, 1.0
# turn_on_faucet: the contact point and the sweep's end, local x from the lever's hub (the sink's faucet_side,
# drawn in -0.06..+0.06 m). 11 cm clears the lever for every offset: the same waypoints with the offset held at
# the training mean (a policy that does not see the lever) turn the handle in 20 of 20 episodes over train-0..4
# and test-0..4, against 16 of 20 at 6 cm, whose misses (train-0, test-2: lever at +0.04) are the 6 cm
# policy's (docs/results/2026-12-22_cpu_oracle_policies/)
FAUCET_CONTACT_SIDE, FAUCET_SWEEP_END = 0.11, -0.10
# turn_on_microwave: the retreat rises this far above the pressed button before it backs away (the oracle policy
# at its own pose: 20 of 20, against 17 of 20 backing straight out; docs/results/2026-12-22_cpu_oracle_policies/)
MICROWAVE_LIFT = 0.10
# close_door: the gripper turns a quarter turn about the vertical before it comes down beside the open door, so
# its narrow side faces the gap between door and wall. Where a layout puts the microwave's hinge 17 cm from a wall
# (test-4), the hand's wide side (20 cm) lodged between wall and door 11 cm above the contact height, and the
# expert took 403-441 steps (elsewhere 255-280); turned, 280-282 there and 268-285 in the other nine kitchens
# (docs/results/2026-12-22_cpu_oracle_policies/)
DOOR_YAW = math.pi / 2


@dataclass
class Waypoint:
    """A target for the gripper: ``local`` = (x, y) in the target fixture's frame, ``z`` world height."""

    local: tuple[float, float]
    z: float
    grip: float = CLOSED
    segment: str = "approach"  # approach | contact | interact | retreat (MimicGen segment labels)
    speed: float = 0.5          # cap on the position action's norm (1.0 = 5 cm per step)
    tol: float = 0.012
    max_steps: int = 60
    hold: int = 0               # extra steps to stay once reached
    yaw: float = 0.0            # gripper rotation about the vertical, relative to its reset orientation


@dataclass
class ExpertResult:
    actions: np.ndarray          # (T, 7)
    success: bool
    steps: int
    segments: list[str] = field(default_factory=list)  # one label per step
    waypoint_index: list[int] = field(default_factory=list)


def task_waypoints(spec: SceneSpec, task: str, fixture_state: dict[str, float], info: dict | None = None) -> list[Waypoint]:
    """The expert's waypoints for ``task`` given the episode's initial fixture state."""
    info = info or {}
    f = spec.fixture(spec.targets[task])
    W = Waypoint
    if task == "close_door":
        # microwave door, hinged on its left edge and open towards the robot: lift the gripper over the door's
        # top edge to its outer side, lower it, then sweep the door shut along an arc about the hinge
        from mobipi_pipeline.sim.mjcf import microwave_door_width

        hinge = np.array([-f.width / 2, -0.01])
        dw = microwave_door_width(f)
        phi0 = fixture_state[f.joint("door").name]
        r, delta = 0.5 * dw, 0.08
        top = f.z + f.height
        zc = f.z + 0.55 * f.height

        def arc(phi, d):
            return hinge + r * np.array([math.cos(phi), -math.sin(phi)]) + d * np.array([-math.sin(phi), -math.cos(phi)])

        p0 = arc(phi0, delta + 0.03)
        y = DOOR_YAW
        pts = [
            W((p0[0] + 0.10, p0[1] + 0.10), top + 0.10, segment="approach", speed=0.6, tol=0.03, max_steps=80, yaw=y),
            W((p0[0], p0[1]), top + 0.10, segment="approach", speed=0.5, tol=0.02, max_steps=60, yaw=y),
            W((p0[0], p0[1]), zc, segment="contact", speed=0.4, tol=0.015, max_steps=60, yaw=y),
        ]
        for phi in np.linspace(phi0 - 0.2, -0.3, 10):
            p = arc(phi, delta - 0.03)
            pts.append(W((p[0], p[1]), zc, segment="interact", speed=0.35, tol=0.02, max_steps=25, yaw=y))
        end = pts[-1].local
        pts.append(W((end[0], end[1] - 0.12), zc + 0.05, segment="retreat", speed=0.5, tol=0.03, max_steps=30, yaw=y))
        return pts
    if task == "close_drawer":
        q = fixture_state[f.joint("drawer").name]
        face = -0.02 - q
        x = drawer_push_x(f)  # near the edge on the robot's side: the same reach for every width
        z = COUNTER_HEIGHT - 0.06 - float(f.params.get("drawer_height", 0.15)) + 0.03
        return [
            W((x, face - 0.12), COUNTER_HEIGHT + 0.08, segment="approach", speed=0.7, tol=0.03, max_steps=120),
            W((x, face - 0.07), z, segment="contact", speed=0.4, tol=0.015, max_steps=80),
            W((x, 0.0), z, segment="interact", speed=0.35, tol=0.015, max_steps=80),
            W((x, -0.15), COUNTER_HEIGHT + 0.08, segment="retreat", speed=0.5, tol=0.03, max_steps=30),
        ]
    if task == "turn_on_faucet":
        # come down beside the lever, clear of it wherever the layouts put it, and sweep it round past its hub
        fx, fy = float(f.params.get("faucet_side", 0.0)), 0.52
        z = COUNTER_HEIGHT + 0.26
        x0, x1 = fx + FAUCET_CONTACT_SIDE, fx + FAUCET_SWEEP_END
        return [
            W((x0, fy - 0.095), z + 0.05, segment="approach", speed=0.6, tol=0.02, max_steps=80),
            W((x0, fy - 0.095), z, segment="contact", speed=0.4, tol=0.012),
            W((x1, fy - 0.095), z, segment="interact", speed=0.3, tol=0.012, max_steps=60),
            W((x1, fy - 0.20), z + 0.10, segment="retreat", speed=0.5, tol=0.03, max_steps=30),
        ]
    if task == "turn_on_microwave":
        from mobipi_pipeline.sim.mjcf import microwave_button_local

        bx, bz = microwave_button_local(f)
        bz += f.z
        from mobipi_pipeline.sim.mjcf import BUTTON_PROUD

        front = -BUTTON_PROUD - 0.012  # local y of the button's face when out (panel face at y = 0)
        return [
            W((bx, front - 0.18), bz + 0.12, segment="approach", speed=0.6, tol=0.03, max_steps=100),
            W((bx, front - 0.05), bz + 0.01, segment="contact", speed=0.4, tol=0.01, max_steps=80),
            # press past the button's 12 mm travel: it bottoms out, so the latch (6 mm) is passed with margin
            W((bx, front + 0.025), bz + 0.01, segment="interact", speed=0.25, tol=0.004, max_steps=25, hold=4),
            # lift off the pressed button before backing away: the way back never passes the face the press
            # starts from, so a policy cannot take the moment before the press for the start of the retreat
            W((bx, front + 0.025), bz + MICROWAVE_LIFT, segment="retreat", speed=0.5, tol=0.02, max_steps=30),
            W((bx, front - 0.18), bz + MICROWAVE_LIFT, segment="retreat", speed=0.6, tol=0.03, max_steps=40, hold=2),
        ]
    if task == "turn_on_stove":
        k = int(info["knob"])
        from mobipi_pipeline.sim.mjcf import stove_knob_local

        kx, ky = stove_knob_local(f, k)
        z = COUNTER_HEIGHT + 0.012 + 0.03
        return [
            W((kx + 0.026, ky - 0.05), z + 0.08, segment="approach", speed=0.6, tol=0.015, max_steps=80),
            W((kx + 0.026, ky - 0.045), z, segment="contact", speed=0.4, tol=0.008, max_steps=50),
            W((kx + 0.026, ky + 0.035), z, segment="interact", speed=0.25, tol=0.008, max_steps=50),
            W((kx + 0.026, ky - 0.04), z + 0.12, segment="retreat", speed=0.5, tol=0.03, max_steps=30),
        ]
    raise ValueError(task)


def _axis_angle(R: np.ndarray) -> np.ndarray:
    c = (np.trace(R) - 1) / 2
    ang = math.acos(max(-1.0, min(1.0, c)))
    if ang < 1e-6:
        return np.zeros(3)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * math.sin(ang))
    return v * ang


class WaypointTracker:
    """Turns world-frame targets into 7-D arm actions for a ``KitchenTaskEnv``."""

    def __init__(self, env):
        self.env = env
        self.site = env.robots[0].eef_site_id["right"]
        self.R_des = self._eef_rot_base()

    def _base(self):
        return self.env.base_pose()

    def _eef_rot_base(self) -> np.ndarray:
        Rw = self.env.sim.data.site_xmat[self.site].reshape(3, 3)
        yaw = self._base()[2]
        Rz = np.eye(3)
        Rz[:2, :2] = rot2(yaw)
        return Rz.T @ Rw

    def eef_world(self) -> np.ndarray:
        return np.array(self.env.sim.data.site_xpos[self.site])

    def action(self, target_world: np.ndarray, grip: float, speed: float, yaw: float = 0.0) -> np.ndarray:
        base = self._base()
        err_w = target_world - self.eef_world()
        err_b = np.concatenate([rot2(base[2]).T @ err_w[:2], [err_w[2]]])
        a_pos = err_b / POS_SCALE
        n = np.linalg.norm(a_pos)
        if n > speed:
            a_pos *= speed / n
        R_des = self.R_des
        if yaw:
            Rz = np.eye(3)
            Rz[:2, :2] = rot2(yaw)
            R_des = Rz @ R_des
        rot_err = _axis_angle(R_des @ self._eef_rot_base().T)
        a_rot = np.clip(rot_err / ROT_SCALE, -0.6, 0.6)
        return np.concatenate([a_pos, a_rot, [grip]])


def waypoint_world(spec: SceneSpec, task: str, wp: Waypoint) -> np.ndarray:
    f = spec.fixture(spec.targets[task])
    xy = local_to_world_xy((f.x, f.y), f.yaw, wp.local)
    return np.array([xy[0], xy[1], wp.z])


def run_expert(env, rng: np.random.Generator | None = None, action_noise: float = 0.0, max_steps: int | None = None,
               settle_steps: int = 5, on_step=None, waypoints: list[Waypoint] | None = None) -> ExpertResult:
    """Execute the expert from the env's current (just reset) state; returns the actions taken and success.
    ``waypoints``: these instead of the task's for this scene and state (e.g. another layout's)."""
    spec, task = env.scene, env.task.name
    wps = waypoints if waypoints is not None else task_waypoints(spec, task, env.fixture_state(), env.episode_info)
    tracker = WaypointTracker(env)
    max_steps = max_steps or env.horizon
    actions, segs, wpi = [], [], []
    success = False
    for i, wp in enumerate(wps):
        target = waypoint_world(spec, task, wp)
        held = 0
        for _ in range(wp.max_steps):
            if len(actions) >= max_steps:
                break
            a = tracker.action(target, wp.grip, wp.speed, wp.yaw)
            if action_noise > 0 and rng is not None:
                a[:6] += rng.normal(0.0, action_noise, 6)
            a = np.clip(a, -1, 1)
            env.step_arm(a)
            actions.append(a)
            segs.append(wp.segment)
            wpi.append(i)
            if on_step is not None:
                on_step(env, a)
            if env._check_success():
                success = True
            if np.linalg.norm(target - tracker.eef_world()) < wp.tol:
                held += 1
                if held > wp.hold:
                    break
        if len(actions) >= max_steps:
            break
    # the last segment (retreat) may complete success (microwave: gripper away); settle a few steps
    for _ in range(settle_steps):
        if len(actions) >= max_steps:
            break
        a = np.zeros(7)
        a[6] = wps[-1].grip if wps else CLOSED
        env.step_arm(a)
        actions.append(a)
        segs.append("retreat")
        wpi.append(len(wps) - 1)
        if on_step is not None:
            on_step(env, a)
        success = env._check_success()
    return ExpertResult(actions=np.asarray(actions, dtype=np.float32).reshape(-1, 7), success=bool(success),
                        steps=len(actions), segments=segs, waypoint_index=wpi)
