"""One physics substep's controllers for the PandaOmron, with robosuite's own arithmetic and none of its lookups.

An env step runs 25 physics substeps, and robosuite runs the robot's composite controller at each: the arm's
operational-space controller (OSC), the torso's joint-position controller, the base's joint-velocity
controller and the gripper's. Its Python around the arithmetic (site lookups by name, a Jacobian call for
every quantity, a full mass matrix per part, getattr-heavy bindings) cost ~8 ms of a ~10 ms step without
cameras: MuJoCo's own substeps are ~2 ms (``benchmarks/sim_speed.py``).

``FusedControl.substep()`` does what ``robot.control(action, policy_step=False)`` does for that controller set,
with the same numpy operations on the same operands in the same order, so the torques, and so the physics, are
the same to the bit (``tests/test_fused_control.py`` compares whole rollouts). The goal-setting substep of each
env step (``policy_step=True``) stays robosuite's, and so does any configuration this module does not know
(``FusedControl.for_robot`` returns ``None``): interpolators, a world-frame OSC, another composite controller.
Each substep leaves the controllers' state (references, Jacobians, origin, torques) as robosuite would, which is
what the next goal-setting substep reads.
"""

from __future__ import annotations

import mujoco
import numpy as np
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

ARM, TORSO, BASE, GRIPPER = "right", "torso", "base", "right_gripper"
_KINDS = {ARM: "OperationalSpaceController", TORSO: "JointPositionController",
          BASE: "MobileBaseJointVelocityController", GRIPPER: "SimpleGripController"}


class FusedControl:
    """The substep controllers of one robot's composite controller (see the module docstring)."""

    def __init__(self, robot, sim):
        cc = robot.composite_controller
        self.model, self.data = sim.model._model, sim.data._data
        self.qvel = self.data.qvel
        self.ctrl = self.data.ctrl
        self.arm, self.torso = cc.part_controllers[ARM], cc.part_controllers[TORSO]
        self.base, self.gripper = cc.part_controllers[BASE], cc.part_controllers[GRIPPER]
        arm = self.arm
        nv = self.model.nv
        self.center_site = sim.model.site_name2id(f"{arm.naming_prefix}{arm.part_name}_center")
        self.ref_site = sim.model.site_name2id(arm.ref_name)
        self.jacp, self.jacr = np.zeros((3, nv)), np.zeros((3, nv))
        self.cjacp, self.cjacr = np.zeros((3, nv)), np.zeros((3, nv))
        self.full_mass = np.ndarray(shape=(nv, nv), dtype=np.float64, order="C")
        self.arm_qv = arm.qvel_index
        self.arm_qp = arm.qpos_index
        self.torso_qv, self.torso_qp = self.torso.qvel_index, self.torso.qpos_index
        ranges = sim.model.actuator_ctrlrange
        self.actuators = []  # per part, in the composite controller's order: (indexes, low, high)
        for name in cc.part_controllers:
            idx = robot._ref_actuators_indexes_dict[name]
            self.actuators.append((idx, ranges[idx, 0], ranges[idx, 1]))
        self.base_scale, self.gripper_scale = (self._action_scale(p) for p in (self.base, self.gripper))
        self.substeps = 0  # how many substeps ran here

    @classmethod
    def for_robot(cls, robot, sim) -> FusedControl | None:
        """A fused substep for ``robot``'s current composite controller, or ``None`` where it is not the set this
        module reproduces (robosuite's own path then runs)."""
        cc = robot.composite_controller
        if type(cc).__name__ != "HybridMobileBase" or list(cc.part_controllers) != [ARM, TORSO, BASE, GRIPPER]:
            return None
        for name, kind in _KINDS.items():
            if type(cc.part_controllers[name]).__name__ != kind:
                return None
        arm, torso = cc.part_controllers[ARM], cc.part_controllers[TORSO]
        base, grip = cc.part_controllers[BASE], cc.part_controllers[GRIPPER]
        if (arm.interpolator_pos is not None or arm.interpolator_ori is not None or arm.input_ref_frame != "base"
                or not arm.use_ori or not arm.lite_physics or arm.num_ref_sites != 1 or not torso.lite_physics
                or torso.interpolator is not None or base.interpolator is not None or grip.interpolator is not None
                or torso.ref_name is not None or not all(robot._enabled_parts.get(n, False) for n in _KINDS)):
            return None
        return cls(robot, sim)

    def ready(self) -> bool:
        """Every part has a goal (after a reset the first goal-setting substep gives them one)."""
        return (self.arm.goal_pos is not None and self.arm.goal_ori is not None and self.torso.goal_qpos is not None
                and self.base.goal_qvel is not None and self.gripper.goal_qvel is not None)

    def substep(self) -> None:
        """``robot.control(action, policy_step=False)``: every part's output, clipped into its actuators' range."""
        m, d, qvel = self.model, self.data, self.qvel
        arm, torso = self.arm, self.torso
        # composite.update_state(): the arm's origin is its mount site's pose
        origin_pos = d.site_xpos[self.center_site].copy()
        origin_ori = d.site_xmat[self.center_site].reshape([3, 3]).copy()
        arm.origin_pos, arm.origin_ori = origin_pos, origin_ori
        # the parts' update(): references, Jacobians (one mj_jacSite for both halves), joints, mass matrix
        mujoco.mj_jacSite(m, d, self.jacp, self.jacr, self.ref_site)
        mujoco.mj_fullM(m, self.full_mass, d.qM)
        mass = self.full_mass
        arm.ref_pos[:] = d.site_xpos[self.ref_site]
        arm.ref_ori_mat[:, :] = d.site_xmat[self.ref_site].reshape([3, 3])
        arm.ref_pos_vel[:] = np.dot(self.jacp, qvel)
        arm.ref_ori_vel[:] = np.dot(self.jacr, qvel)
        arm.J_pos[:, :] = self.jacp[:, self.arm_qv]
        arm.J_ori[:, :] = self.jacr[:, self.arm_qv]
        arm.J_full[:3] = arm.J_pos
        arm.J_full[3:] = arm.J_ori
        arm.joint_pos = d.qpos[self.arm_qp]
        arm.joint_vel = qvel[self.arm_qv]
        arm.mass_matrix = mass[self.arm_qv, :][:, self.arm_qv]
        outputs = [self._arm_torques(arm, origin_pos, origin_ori), self._torso_torques(torso, mass),
                   self._scaled_velocities(self.base, self.base_scale),
                   self._scaled_velocities(self.gripper, self.gripper_scale)]
        for (idx, low, high), out in zip(self.actuators, outputs):
            self.ctrl[idx] = np.clip(out, low, high)
        self.substeps += 1

    def _arm_torques(self, c, origin_pos, origin_ori) -> np.ndarray:
        """OperationalSpaceController.run_controller after its update(), base-frame goals, no interpolator."""
        d, qvel = self.data, self.qvel
        desired_world_pos = origin_pos + np.dot(origin_ori, c.goal_pos)
        desired_world_ori = np.dot(origin_ori, c.goal_ori)
        ori_error = orientation_error(desired_world_ori, c.ref_ori_mat)
        position_error = desired_world_pos - c.ref_pos
        mujoco.mj_jacSite(self.model, d, self.cjacp, self.cjacr, self.center_site)
        base_pos_vel = np.dot(self.cjacp, qvel)
        vel_pos_error = -(c.ref_pos_vel - base_pos_vel)
        desired_force = np.multiply(position_error, c.kp[0:3]) + np.multiply(vel_pos_error, c.kd[0:3])
        base_ori_vel = np.dot(self.cjacr, qvel)
        vel_ori_error = -(c.ref_ori_vel - base_ori_vel)
        desired_torque = np.multiply(ori_error, c.kp[3:6]) + np.multiply(vel_ori_error, c.kd[3:6])
        lambda_full, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(c.mass_matrix, c.J_full, c.J_pos, c.J_ori)
        if c.uncoupling:
            decoupled_wrench = np.concatenate([np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)])
        else:
            decoupled_wrench = np.dot(lambda_full, np.concatenate([desired_force, desired_torque]))
        c.torques = np.dot(c.J_full.T, decoupled_wrench) + d.qfrc_bias[self.arm_qv]
        c.torques += nullspace_torques(c.mass_matrix, nullspace_matrix, c.initial_joint, c.joint_pos, c.joint_vel)
        return c.torques

    def _torso_torques(self, c, mass) -> np.ndarray:
        """JointPositionController.run_controller after its update(), no interpolator."""
        d = self.data
        c.joint_pos = d.qpos[self.torso_qp]
        c.joint_vel = self.qvel[self.torso_qv]
        c.mass_matrix = mass[self.torso_qv, :][:, self.torso_qv]
        position_error = c.goal_qpos - c.joint_pos
        desired_torque = np.multiply(position_error, c.kp) + np.multiply(-c.joint_vel, c.kd)
        if c.use_torque_compensation:
            c.torques = np.dot(c.mass_matrix, desired_torque) + d.qfrc_bias[self.torso_qv]
        else:
            c.torques = desired_torque
        return c.torques

    @staticmethod
    def _action_scale(c) -> tuple[np.ndarray, np.ndarray]:
        """(bias, weight) that map a [-1, 1] goal velocity into the part's actuator range, as its controller does."""
        ctrl_range = np.stack([c.actuator_min, c.actuator_max], axis=-1)
        return 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0]), 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])

    def _scaled_velocities(self, c, scale) -> np.ndarray:
        """The base's and the gripper's run_controller after their update(): goal velocities into actuator range."""
        c.joint_pos = self.data.qpos[c.qpos_index]
        c.joint_vel = self.qvel[c.qvel_index]
        desired = np.array(c.goal_qvel)
        if getattr(c, "use_action_scaling", True):
            bias, weight = scale
            c.vels = bias + weight * desired
        else:
            c.vels = desired
        return c.vels
