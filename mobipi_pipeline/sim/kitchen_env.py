"""robosuite environments of the five kitchen tasks with a PandaOmron in a procedural kitchen.

``KitchenTaskEnv(scene, task)`` is a robosuite ``ManipulationEnv``: the arena is the scene's MJCF, the robot a
PandaOmron whose base can be teleported to any (x, y, yaw) (with a MuJoCo contact check), and policies act
through a 7-D arm interface (OSC pose delta in the base frame + gripper) while the base holds still. Base
cameras ``agentview_left`` / ``agentview_right`` sit on the mobile base support; images are the right way up
(OpenCV convention). ``render_views`` gives RGB, metric depth and fixture labels on demand.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import threading
import xml.etree.ElementTree as ET
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass

import numpy as np

import mobipi_pipeline.sim  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import mujoco
import robosuite.macros as macros

macros.IMAGE_CONVENTION = "opencv"
macros.CONSOLE_LOGGING_LEVEL = "WARNING"

from robosuite.controllers import load_composite_controller_config  # noqa: E402
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv  # noqa: E402
from robosuite.models.arenas import Arena  # noqa: E402
from robosuite.models.robots.robot_model import RobotModel  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402
from robosuite.utils.log_utils import ROBOSUITE_DEFAULT_LOGGER  # noqa: E402

from mobipi_pipeline.errors import InputError, unknown_choice  # noqa: E402
from mobipi_pipeline.sim import frustum_cull, gl_contexts  # noqa: E402
from mobipi_pipeline.sim.fused_control import FusedControl  # noqa: E402
from mobipi_pipeline.sim.geometry import camera_look_quat, fmt, rot2  # noqa: E402
from mobipi_pipeline.sim.mjcf import scene_to_mjcf  # noqa: E402
from mobipi_pipeline.sim.scene_spec import SceneSpec  # noqa: E402
from mobipi_pipeline.sim.tasks import (  # noqa: E402
    BUTTON_PRESS_THRESHOLD, CONTROL_FREQ, check_success, faucet_on, get_task, knob_on, sample_initial_state,
    training_base_pose,
)

ROBOSUITE_DEFAULT_LOGGER.setLevel("WARNING")
gl_contexts.install()  # each env renders (and frees) in its own GL context

ROBOT = "PandaOmron"
BASE_BODY = "mobilebase0_base"
SUPPORT_BODY = "mobilebase0_support"
BASE_JOINTS = ("mobilebase0_joint_mobile_forward", "mobilebase0_joint_mobile_side", "mobilebase0_joint_mobile_yaw")
YAW_PIVOT = np.array([-0.21, 0.0])  # the yaw joint's position in the base frame
# Base cameras in the mobile-base support frame (reference: (-0.5, +-0.35, 1.05), fovy 60, looking forward-down).
from mobipi_pipeline.sim.camera_rig import BASE_CAMERA_RIG as BASE_CAMERAS  # noqa: E402
from mobipi_pipeline.sim.cameras import CAMERAS, EYE_IN_HAND  # noqa: E402,F401
ROBOT_PREFIXES = ("robot0_", "mobilebase0_", "gripper0_")
LABEL_BACKGROUND, LABEL_ROBOT = 0, 1
_CONTENT_TYPE = re.compile(r' content_type="[^"]*"')
# Arm joints at reset: tucked (gripper 0.34 m ahead of the base point, 1.28 m high, pointing down) so the arm
# clears countertop appliances at the training poses and occludes less of the base cameras' view.
INIT_ARM_QPOS = np.array([0.0, -0.7, 0.0, -2.6, 0.0, 1.9, math.pi / 4])


MOBILE_ACTION_DIM = 10  # arm 7 + base 3 (bc_with_nav policies)
BASE_ACTIVE = 0.05      # |base input| above this in any entry -> base mode

class KitchenArena(Arena):
    """A robosuite arena made from MJCF text (written to a private temp file for robosuite's loader)."""

    def __init__(self, xml_text: str):
        fd, path = tempfile.mkstemp(suffix=".xml", prefix="mobipi_arena_")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(xml_text)
            super().__init__(path)
        finally:
            os.unlink(path)


@dataclass
class RenderedView:
    rgb: np.ndarray                 # (H, W, 3) uint8
    depth: np.ndarray | None        # (H, W) float32, metres along the optical axis
    labels: np.ndarray | None       # (H, W) int32 fixture label ids (see ``label_names``)


_CACHED_ROBOT_CLASSES: dict[type, type] = {}


def cache_action_dim(robot) -> None:
    """Keep ``robot.action_dim`` per composite controller. robosuite's property rebuilds the controller's
    action limits (a dozen numpy concatenations) on every call, and the robot asserts the action's length with
    it three times per physics substep, 75 times an env step: ~12 % of a step without cameras (cProfile). The
    dimension only changes with the controller (a new one at every reset), so the value is recomputed when the
    controller is a new object; the physics and every observation stay bit for bit the same."""
    base = type(robot)
    if base in _CACHED_ROBOT_CLASSES.values():
        return
    if base not in _CACHED_ROBOT_CLASSES:
        original = base.action_dim.fget

        def action_dim(self):
            controller = self.composite_controller
            cached = self.__dict__.get("_mobipi_action_dim")
            if cached is None or cached[0] is not controller:
                cached = self.__dict__["_mobipi_action_dim"] = (controller, original(self))
            return cached[1]

        _CACHED_ROBOT_CLASSES[base] = type(base.__name__, (base,), {"action_dim": property(action_dim),
                                                                     "__module__": base.__module__})
    robot.__class__ = _CACHED_ROBOT_CLASSES[base]


_ROBOT_ALONE = threading.local()  # .skip: this thread is loading a KitchenTaskEnv's robots
_robosuite_set_mujoco_model = RobotModel.set_mujoco_model


def _set_mujoco_model(self, mujoco_model=None):
    if mujoco_model is None and getattr(_ROBOT_ALONE, "skip", False):
        return
    _robosuite_set_mujoco_model(self, mujoco_model)


RobotModel.set_mujoco_model = _set_mujoco_model


@contextmanager
def robot_alone_not_compiled():
    """Leave out the robot-alone MjModel that robosuite's ``Robot.load_model`` compiles (``RobotModel.
    set_mujoco_model``) while this thread loads the robots. Nothing in robosuite or here reads that model, and it
    is the one compile of the robot's full-detail visual meshes (the kitchen's own compile takes their decimated
    copies): ~1.3 s of the first env in every process. The kitchen's compiled model is the same to the byte
    (``tests/test_kitchen_env.py``). Other threads and other robosuite envs compile it as robosuite does."""
    before = getattr(_ROBOT_ALONE, "skip", False)
    _ROBOT_ALONE.skip = True
    try:
        yield
    finally:
        _ROBOT_ALONE.skip = before


class KitchenTaskEnv(ManipulationEnv):
    """One task in one kitchen. See the module docstring.

    Args:
        scene: the kitchen's spec.
        task: one of ``TASKS``.
        camera_names: cameras rendered into observations (``<name>_image``) at every step.
        camera_size: side of the square observation images.
        camera_depths / camera_segmentations: robosuite observation options (``None`` = off).
        seed: seeds robosuite's generator; episodes are seeded by ``reset_episode(seed)``.
        low_detail_robot: render the robot with decimated visual meshes (``mesh_lod``; physics unchanged).
        frustum_cull: leave the geoms outside a fixed camera's frustum out of its renders (``frustum_cull``;
            the same images to the bit; x1.14 on a render on llvmpipe).
        fused_control: run the controllers of the substeps between goals through ``fused_control`` (the same
            physics to the bit, without robosuite's lookups).
        compile_robot_alone: load the robot as robosuite does, compiling it alone first (off:
            ``robot_alone_not_compiled``; the same compiled model to the byte, ~1.3 s less for a process's first env).
    """

    def __init__(self, scene: SceneSpec, task: str, camera_names=("agentview_left", "agentview_right"),
                 camera_size: int = 128, camera_depths: bool = False, use_camera_obs: bool = True,
                 has_offscreen_renderer: bool = True, horizon: int | None = None, seed: int = 0,
                 arm_controller_overrides: dict | None = None, low_detail_robot: bool = True,
                 frustum_cull: bool = True, fused_control: bool = True, compile_robot_alone: bool = False):
        self.scene = scene
        self.task = get_task(task)
        camera_names = list(camera_names)
        for c in camera_names:
            if c not in CAMERAS:
                raise unknown_choice("camera", c, CAMERAS)
        self._mjcf_text = scene_to_mjcf(scene)
        self._low_detail_robot = low_detail_robot
        self._frustum_cull = frustum_cull
        self._fused_control = fused_control
        self._compile_robot_alone = compile_robot_alone
        self._fused: tuple[object, FusedControl | None] = (None, None)  # (composite controller, its fused substep)
        self._requested_pose: np.ndarray | None = None
        self._task_horizon = horizon is None  # the horizon follows the task (``set_task``)
        self._episode_seed = 0
        self.episode_info: dict = {}
        cfg = load_composite_controller_config(robot=ROBOT)
        if arm_controller_overrides:
            cfg["body_parts"]["right"].update(arm_controller_overrides)
        super().__init__(
            robots=ROBOT, controller_configs=cfg, initialization_noise=None,
            use_camera_obs=use_camera_obs and bool(camera_names), has_renderer=False,
            has_offscreen_renderer=has_offscreen_renderer, render_camera=None,
            control_freq=CONTROL_FREQ, horizon=horizon or self.task.horizon, ignore_done=True, hard_reset=False,
            camera_names=camera_names or ["agentview_left"], camera_heights=camera_size, camera_widths=camera_size,
            camera_depths=camera_depths, camera_segmentations=None, seed=seed, lite_physics=True,
        )
        for robot in self.robots:
            cache_action_dim(robot)

    # --- model -------------------------------------------------------------------------------------------
    def _load_robots(self):
        with nullcontext() if self._compile_robot_alone else robot_alone_not_compiled():
            super()._load_robots()

    def _load_model(self):
        super()._load_model()
        robot_model = self.robots[0].robot_model
        self.robots[0].init_qpos = INIT_ARM_QPOS.copy()
        robot_model.set_base_xpos([0.0, 0.0, 0.0])
        support = robot_model.worldbody.find(f".//body[@name='{SUPPORT_BODY}']")
        if support is None:
            raise RuntimeError(f"robot model has no body {SUPPORT_BODY}")
        for name, (pos, forward) in BASE_CAMERAS.items():
            ET.SubElement(support, "camera", {"name": name, "mode": "fixed", "pos": fmt(pos),
                                              "quat": fmt(camera_look_quat(forward), 6), "fovy": "60"})
        if self._low_detail_robot:
            from mobipi_pipeline.sim.mesh_lod import decimate_visual_meshes

            decimate_visual_meshes(robot_model)
        arena = KitchenArena(self._mjcf_text)
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot_model])

    def _initialize_sim(self, xml_string=None):
        super()._initialize_sim(xml_string)
        # Software rendering: no MSAA and no shadow map, set on the compiled model before any render context
        # exists (robosuite's base model carries its own <visual> that would win an MJCF merge).
        self.sim.model._model.vis.quality.offsamples = 0
        self.sim.model._model.vis.quality.shadowsize = 0

    def _setup_references(self):
        super()._setup_references()
        m = self.sim.model
        self._base_qpos_idx = [m.get_joint_qpos_addr(j) for j in BASE_JOINTS]
        self._base_qvel_idx = [m.get_joint_qvel_addr(j) for j in BASE_JOINTS]
        self._base_body_id = m.body_name2id(BASE_BODY)
        self._fixture_joints = {}
        for f in self.scene.fixtures:
            for j in f.joints:
                self._fixture_joints[j.name] = (m.get_joint_qpos_addr(j.name), m.get_joint_qvel_addr(j.name))
        # fixture labels: 0 background (floor, walls), 1 robot, then one id per fixture in spec order
        self.label_names = ["background", "robot"] + [f.name for f in self.scene.fixtures]
        fixture_ids = {f.name: i + 2 for i, f in enumerate(self.scene.fixtures)}
        self._geom_label = np.zeros(m.ngeom + 1, dtype=np.int32)
        self._robot_geom = np.zeros(m.ngeom, dtype=bool)
        for g in range(m.ngeom):
            name = m.geom_id2name(g) or ""
            body = m.body_id2name(m.geom_bodyid[g]) or ""
            if name.startswith(ROBOT_PREFIXES) or body.startswith(ROBOT_PREFIXES):
                self._geom_label[g] = LABEL_ROBOT
                self._robot_geom[g] = True
            elif "__" in name and name.split("__")[0] in fixture_ids:
                self._geom_label[g] = fixture_ids[name.split("__")[0]]
        self._indicators = []
        for f in self.scene.fixtures_of("sink"):
            self._indicators.append(("water", m.geom_name2id(f"{f.name}__water"), f))
        for f in self.scene.fixtures_of("stove"):
            for i in range(6):
                self._indicators.append((f"burner{i}", m.geom_name2id(f"{f.name}__burner{i}"), f))
        self._microwaves = [(f, m.get_joint_qpos_addr(f.joint("button").name), m.get_joint_qpos_addr(f.joint("on_flag").name),
                             m.body_name2id(f"{f.name}__button_body")) for f in self.scene.fixtures_of("microwave")]
        self._target = self.scene.fixture(self.scene.targets[self.task.name])

    def _reset_internal(self):
        super()._reset_internal()
        ctx = self.sim._render_context_offscreen
        if ctx is not None:
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
                ctx.scn.flags[flag] = 0
            if self._frustum_cull:  # with those three off, a geom outside the frustum adds no pixel
                frustum_cull.install(ctx)
        rng = np.random.default_rng([int(self._episode_seed), sum(map(ord, self.task.name))])
        state, info = sample_initial_state(self.scene, self.task.name, rng)
        self.episode_info = {**info, "seed": int(self._episode_seed)}
        self.set_fixture_state(state, forward=False)
        pose = self._requested_pose if self._requested_pose is not None else training_base_pose(self.scene, self.task.name)
        self.set_base_pose(pose, forward=False)
        self.sim.forward()
        self._update_indicators()
        self._clear_arm_goals()

    def _clear_arm_goals(self):
        """robosuite's controller reset leaves each OSC arm goal in world coordinates, but this arm takes its
        goals in the base frame, and in base mode the goal is kept as it is ("desired"): the first drive after a
        reset tore the tucked arm up and out (the gripper 0.65 m higher), so every navigated episode started far
        outside the demos. Cleared, the next step sets the goal from the achieved pose in the base frame (arm
        steps alone are unaffected: they always start from the achieved pose)."""
        robot = self.robots[0]
        for arm in robot.arms:
            ctrl = robot.composite_controller.part_controllers[arm]
            ctrl.goal_pos = ctrl.goal_ori = None

    def set_task(self, task: str) -> None:
        """Switch to another task in the same kitchen: the model does not depend on the task, so one env serves
        every task's episodes. The new target, initial state and training pose hold from the next reset on (an
        env built for ``task`` resets the same); so does its horizon, unless the env was built with one."""
        self.task = get_task(task)
        self._target = self.scene.fixture(self.scene.targets[self.task.name])
        if self._task_horizon:
            self.horizon = self.task.horizon

    def reset_episode(self, seed: int = 0, base_pose=None):
        """Reset with an episode seed (initial fixture state, stove knob) and an optional base pose."""
        self._episode_seed = int(seed)
        self._requested_pose = None if base_pose is None else np.asarray(base_pose, dtype=float).reshape(3)
        return self.reset()

    # --- base --------------------------------------------------------------------------------------------
    @staticmethod
    def base_joint_values(pose) -> np.ndarray:
        """Joint values (forward, side, yaw) that put the base point at world pose (x, y, yaw).

        The three joints sit on one body built at the origin: two slides, then a hinge about ``YAW_PIVOT``,
        so origin = (f, s) + p - R(yaw) p.
        """
        x, y, yaw = (float(v) for v in pose)
        fs = np.array([x, y]) - YAW_PIVOT + rot2(yaw) @ YAW_PIVOT
        return np.array([fs[0], fs[1], yaw])

    def set_base_pose(self, pose, forward: bool = True):
        q = self.base_joint_values(pose)
        for idx, v in zip(self._base_qpos_idx, q):
            self.sim.data.qpos[idx] = v
        for idx in self._base_qvel_idx:
            self.sim.data.qvel[idx] = 0.0
        if forward:
            self.sim.forward()

    def base_pose(self) -> np.ndarray:
        """The base point's current world pose (x, y, yaw)."""
        pos = self.sim.data.body_xpos[self._base_body_id]
        mat = self.sim.data.body_xmat[self._base_body_id].reshape(3, 3)
        return np.array([pos[0], pos[1], math.atan2(mat[1, 0], mat[0, 0])])

    def robot_contacts(self) -> list[tuple[str, str, float]]:
        """Contacts between the robot and anything but the floor: (robot geom, other geom, distance)."""
        m, d = self.sim.model, self.sim.data
        out = []
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            r1, r2 = self._robot_geom[g1], self._robot_geom[g2]
            if r1 == r2:
                continue
            rg, og = (g1, g2) if r1 else (g2, g1)
            oname = m.geom_id2name(og) or f"geom{og}"
            if oname == "floor":
                continue
            out.append((m.geom_id2name(rg) or f"geom{rg}", oname, float(c.dist)))
        return out

    def base_pose_collides(self, pose, tolerance: float = 1e-4) -> bool:
        """Ground truth from MuJoCo: does the robot, teleported to ``pose``, penetrate any fixture or wall?

        The simulator state is restored afterwards.
        """
        saved = self.sim.get_state()
        try:
            self.set_base_pose(pose)
            return any(dist < -tolerance for _, _, dist in self.robot_contacts())
        finally:
            self.sim.set_state(saved)
            self.sim.forward()

    # --- fixtures ----------------------------------------------------------------------------------------
    def fixture_state(self) -> dict[str, float]:
        q = self.sim.data.qpos
        return {name: float(q[a]) for name, (a, _) in self._fixture_joints.items()}

    def set_fixture_state(self, state: dict[str, float], forward: bool = True):
        for name, v in state.items():
            if name not in self._fixture_joints:
                raise unknown_choice("fixture joint", name, self._fixture_joints)
            a, va = self._fixture_joints[name]
            self.sim.data.qpos[a] = v
            self.sim.data.qvel[va] = 0.0
        if forward:
            self.sim.forward()
            self._update_indicators()

    def gripper_to_button(self) -> float:
        f, _, _, body = [mw for mw in self._microwaves if mw[0].name == self._target.name][0] if self.task.name == "turn_on_microwave" else self._microwaves[0]
        eef = self.sim.data.site_xpos[self.robots[0].eef_site_id["right"]]
        return float(np.linalg.norm(eef - self.sim.data.body_xpos[body]))

    def _pre_action(self, action, policy_step=False):
        robot = self.robots[0]
        if not policy_step and self._fused_control and len(self.robots) == 1:
            owner, fused = self._fused
            if owner is not robot.composite_controller:  # robosuite builds new controllers at every reset
                fused = FusedControl.for_robot(robot, self.sim)
                self._fused = (robot.composite_controller, fused)
            if fused is not None and fused.ready():
                fused.substep()
                return
        super()._pre_action(action, policy_step)

    def _post_action(self, action):
        # latch microwaves: a press past the threshold sets the "on" flag joint, which stays set
        for f, btn, flag, _ in self._microwaves:
            if self.sim.data.qpos[btn] > BUTTON_PRESS_THRESHOLD:
                self.sim.data.qpos[flag] = f.joint("on_flag").opened
        self._update_indicators()
        return super()._post_action(action)

    def _update_indicators(self):
        q = self.fixture_state()
        rgba = self.sim.model.geom_rgba
        for kind, gid, f in self._indicators:
            if kind == "water":
                rgba[gid] = (0.35, 0.6, 0.95, 0.75 if faucet_on(f, q) else 0.0)
            else:
                on = knob_on(q[f.joint("knob" + kind[len("burner"):]).name])
                rgba[gid] = (0.9, 0.15, 0.05, 1.0) if on else (0.12, 0.12, 0.12, 1.0)

    # --- task --------------------------------------------------------------------------------------------
    def _check_success(self) -> bool:
        dist = self.gripper_to_button() if self.task.name == "turn_on_microwave" else None
        return check_success(self.scene, self.task.name, self.fixture_state(), self.episode_info, gripper_to_button=dist)

    def reward(self, action=None) -> float:
        return 1.0 if self._check_success() else 0.0

    def arm_action(self, arm7) -> np.ndarray:
        """The robot's full 12-D action for a 7-D arm action (OSC delta xyz, axis-angle, gripper); base still."""
        arm7 = np.asarray(arm7, dtype=float).reshape(-1)
        if arm7.shape != (7,):
            raise InputError(f"arm action must have 7 entries (dx, dy, dz, dax, day, daz, gripper), got {arm7.shape}")
        full = np.zeros(self.action_dim)
        idx = self.robots[0].composite_controller._action_split_indexes
        a0, a1 = idx["right"]
        full[a0:a1] = np.clip(arm7[:6], -1, 1)
        g0, g1 = idx["right_gripper"]
        full[g0:g1] = np.clip(arm7[6], -1, 1)
        full[-1] = -1.0  # arm mode: the base holds still
        return full

    def step_arm(self, arm7):
        return self.step(self.arm_action(arm7))

    def mobile_action(self, a10) -> np.ndarray:
        """The full action for a 10-D mobile action: arm (7, as ``arm_action``) then the base controller's three
        inputs (forward, side, turn; each in [-1, 1]). A base part above ``BASE_ACTIVE`` in any entry drives
        the base (arm still); otherwise the arm moves and the base holds."""
        a10 = np.asarray(a10, dtype=float).reshape(-1)
        if a10.shape != (MOBILE_ACTION_DIM,):
            raise InputError(f"mobile action must have {MOBILE_ACTION_DIM} entries (arm 7 + base 3), got {a10.shape}")
        if np.abs(a10[7:]).max() <= BASE_ACTIVE:
            return self.arm_action(a10[:7])
        full = np.zeros(self.action_dim)
        b0, b1 = self.robots[0].composite_controller._action_split_indexes["base"]
        full[b0:b1] = np.clip(a10[7:], -1, 1)
        full[-1] = 1.0  # base mode
        return full

    def base_part(self, full_action) -> np.ndarray:
        """The base controller's three inputs inside a full action (zeros unless in base mode)."""
        full = np.asarray(full_action, dtype=float)
        if full[-1] <= 0:
            return np.zeros(3)
        b0, b1 = self.robots[0].composite_controller._action_split_indexes["base"]
        return full[b0:b1].copy()

    def step_policy_action(self, action):
        """Step with a policy's action: 7-D (arm only) or 10-D (arm + base)."""
        a = np.asarray(action, dtype=float).reshape(-1)
        return self.step(self.mobile_action(a) if len(a) == MOBILE_ACTION_DIM else self.arm_action(a))

    # --- rendering ---------------------------------------------------------------------------------------
    def model_xml(self) -> str:
        """The compiled model as MJCF text (robosuite's ``get_xml``), the same for the same kitchen whatever this
        process compiled before. MuJoCo writes a mesh's ``content_type`` only where this compile read the file
        itself, not where its in-memory asset cache held it (an earlier env's compile), so the first env of a
        process and every later one wrote different text; the attribute only restates the file's extension,
        so it is left out."""
        return _CONTENT_TYPE.sub("", self.sim.model.get_xml())

    def render_views(self, cameras, size: int = 128, depth: bool = True, segmentation: bool = True) -> dict[str, RenderedView]:
        """Render cameras now: RGB (uint8), metric depth and fixture labels, right way up."""
        if self.sim._render_context_offscreen is None:
            raise RuntimeError("this env was built without an offscreen renderer")
        out = {}
        for cam in cameras:
            if cam not in CAMERAS:
                raise unknown_choice("camera", cam, CAMERAS)
            out[cam] = self._render(cam, size, depth, segmentation)
        return out

    def _render(self, cam: str, size: int, depth: bool, segmentation: bool) -> RenderedView:
        m = self.sim.model
        extent = m.stat.extent
        near, far = m.vis.map.znear * extent, m.vis.map.zfar * extent
        if depth:
            rgb, z = self.sim.render(width=size, height=size, camera_name=cam, depth=True)
            z = (near / (1.0 - z * (1.0 - near / far))).astype(np.float32)[::-1].copy()
        else:
            rgb, z = self.sim.render(width=size, height=size, camera_name=cam), None
        labels = None
        if segmentation:
            seg = self.sim.render(width=size, height=size, camera_name=cam, segmentation=True)
            geom_ids = np.where(seg[..., 0] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 1], -1)
            labels = self._geom_label[geom_ids][::-1].copy()
            labels[geom_ids[::-1] < 0] = LABEL_BACKGROUND
        return RenderedView(rgb=np.ascontiguousarray(rgb[::-1]), depth=z, labels=labels)

    def render_from_pose(self, c2w: np.ndarray, size: int, fovy_deg: float = 60.0, depth: bool = True,
                         segmentation: bool = True) -> RenderedView:
        """Render from an arbitrary camera pose (4x4 camera-to-world, OpenGL axes: x right, y up, looking -z)."""
        from mobipi_pipeline.sim.geometry import mat_to_quat
        from mobipi_pipeline.sim.mjcf import SCAN_CAMERA

        m = self.sim.model._model
        cid = self.sim.model.camera_name2id(SCAN_CAMERA)
        m.cam_pos[cid] = np.asarray(c2w)[:3, 3]
        m.cam_quat[cid] = mat_to_quat(np.asarray(c2w)[:3, :3])
        m.cam_fovy[cid] = fovy_deg
        self.sim.forward()
        return self._render(SCAN_CAMERA, size, depth, segmentation)

    def target_label(self) -> int:
        return self.label_names.index(self._target.name)

    def label_geom_xy(self, name: str) -> np.ndarray:
        """(n, 2) world xy of the centres of the geoms that carry fixture label ``name``, in the current state."""
        if name not in self.label_names:
            raise unknown_choice("fixture label", name, self.label_names)
        mine = self._geom_label[:-1] == self.label_names.index(name)
        return np.array(self.sim.data.geom_xpos[mine, :2])

    def camera_intrinsics(self, cam: str, size: int) -> np.ndarray:
        fovy = float(self.sim.model.cam_fovy[self.sim.model.camera_name2id(cam)])
        f = size / (2 * math.tan(math.radians(fovy) / 2))
        return np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])

