"""The five kitchen tasks: target fixture, initial state, success check, language, object phrase, training pose.

Everything here is a pure function of the scene spec and the fixture joint values, so success can be checked
on any simulator state (and tested without an environment). Semantics follow the RoboCasa single-stage tasks
used by the paper (../shared/guide/reference-facts.md, "Tasks").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobipi_pipeline.errors import unknown_choice
from mobipi_pipeline.sim.footprint import initial_fixture_state
from mobipi_pipeline.sim.geometry import local_to_world_xy, wrap_angle
from mobipi_pipeline.sim.scene_spec import MICROWAVE_SETBACK, SceneSpec

HORIZON = 500
CONTROL_FREQ = 20
CLOSED_THRESHOLD = 0.05          # normalised joint value at or below which a door / drawer counts as closed
FAUCET_ON_THRESHOLD = 0.25       # |normalised handle angle| at or above which water runs (0.39 rad)
KNOB_ON_MIN = 0.35               # stove knob on: 0.35 <= |angle| <= 2 pi - 0.35
BUTTON_PRESS_THRESHOLD = 0.006   # button travel (m) that latches the microwave on
GRIPPER_FAR_FROM_BUTTON = 0.10   # metres between gripper and button for microwave success
BACK_FROM_COUNTER = 0.20         # training pose: base point this far behind the counter's front edge
DRAWER_BACK = 0.23
DRAWER_SIDE_EXTRA = 0.30
CLOSE_DOOR_SIDE_SHIFT = 0.12


@dataclass(frozen=True)
class Task:
    name: str
    target_kind: str
    description: str
    object_phrase: str
    horizon: int = HORIZON


TASKS: dict[str, Task] = {
    t.name: t
    for t in (
        Task("close_door", "microwave", "close the microwave door", "microwave door"),
        Task("turn_on_faucet", "sink", "turn on the sink faucet", "sink faucet"),
        Task("turn_on_microwave", "microwave", "press the start button on the microwave", "microwave"),
        Task("close_drawer", "drawer_cabinet", "close the drawer", "open drawer"),
        Task("turn_on_stove", "stove", "turn on the stove burner", "stove"),
    )
}
KNOB_NAMES = ("rear left", "rear centre", "rear right", "front left", "front centre", "front right")


def get_task(name: str) -> Task:
    if name not in TASKS:
        raise unknown_choice("task", name, TASKS)
    return TASKS[name]


def _pose_in_front(spec: SceneSpec, fixture, lx: float, ly: float) -> np.ndarray:
    xy = local_to_world_xy((fixture.x, fixture.y), fixture.yaw, (lx, ly))
    return np.array([xy[0], xy[1], float(wrap_angle(fixture.yaw + math.pi / 2))])


def training_base_pose(spec: SceneSpec, task: str) -> np.ndarray:
    """The fixed base pose (x, y, yaw) the task's demos are collected from, relative to its target fixture."""
    get_task(task)
    f = spec.fixture(spec.targets[task])
    if task in ("close_door", "turn_on_microwave"):
        # close_door: shifted towards the control panel so the door's swing (hinge on the left) clears the arm
        lx = CLOSE_DOOR_SIDE_SHIFT if task == "close_door" else 0.0
        return _pose_in_front(spec, f, lx, -MICROWAVE_SETBACK - BACK_FROM_COUNTER)
    if task == "close_drawer":
        # beside the open drawer, always on the same side (the fixture's local -x): with the side alternating
        # across training layouts only the images could tell the policy which way to reach
        return _pose_in_front(spec, f, -(f.width / 2 + DRAWER_SIDE_EXTRA), -DRAWER_BACK)
    return _pose_in_front(spec, f, 0.0, -BACK_FROM_COUNTER)


def task_language(task: str, knob: int | None = None) -> str:
    t = get_task(task)
    if task == "turn_on_stove" and knob is not None:
        return f"turn on the {KNOB_NAMES[knob]} burner of the stove"
    return t.description


def sample_initial_state(spec: SceneSpec, task: str, rng: np.random.Generator) -> tuple[dict[str, float], dict]:
    """Random initial joint values for an episode, plus episode info (e.g. the chosen stove knob)."""
    get_task(task)
    info: dict = {}
    state: dict[str, float] = {}
    for f in spec.fixtures:
        for j in f.joints:
            state[j.name] = j.closed
    if task in ("close_door", "close_drawer"):
        state.update(initial_fixture_state(spec, task, fraction=float(rng.uniform(0.90, 1.00))))
    if task == "turn_on_stove":
        info["knob"] = int(rng.integers(6))
    info["language"] = task_language(task, info.get("knob"))
    return state, info


def check_success(spec: SceneSpec, task: str, joint_values: dict[str, float], info: dict | None = None,
                  gripper_to_button: float | None = None) -> bool:
    """Success of ``task`` given fixture joint values (and, for the microwave, the gripper-button distance)."""
    get_task(task)
    info = info or {}
    f = spec.fixture(spec.targets[task])
    if task == "close_door":
        return all(j.normalised(joint_values[j.name]) <= CLOSED_THRESHOLD for j in f.joints if j.name.endswith("__door"))
    if task == "close_drawer":
        return all(j.normalised(joint_values[j.name]) <= CLOSED_THRESHOLD for j in f.joints if j.name.endswith("__drawer"))
    if task == "turn_on_faucet":
        return faucet_on(f, joint_values)
    if task == "turn_on_microwave":
        on = microwave_on(f, joint_values)
        far = gripper_to_button is not None and gripper_to_button > GRIPPER_FAR_FROM_BUTTON
        return bool(on and far)
    if task == "turn_on_stove":
        knob = info.get("knob")
        if knob is None:
            raise ValueError("turn_on_stove needs the episode's chosen knob in info['knob']")
        return knob_on(joint_values[f.joint(f"knob{knob}").name])
    raise AssertionError(task)


def faucet_on(sink, joint_values: dict[str, float]) -> bool:
    j = sink.joint("handle")
    return abs(j.normalised(joint_values[j.name])) >= FAUCET_ON_THRESHOLD


def microwave_on(microwave, joint_values: dict[str, float]) -> bool:
    j = microwave.joint("on_flag")
    return joint_values[j.name] >= 0.5 * j.opened


def knob_on(angle: float) -> bool:
    a = abs(float(angle)) % (2 * math.pi)
    return KNOB_ON_MIN <= a <= 2 * math.pi - KNOB_ON_MIN


def goal_state(spec: SceneSpec, task: str, info: dict | None = None) -> dict[str, float]:
    """Joint values that satisfy the task (used by tests that drive joints to the goal)."""
    info = info or {}
    f = spec.fixture(spec.targets[task])
    if task in ("close_door", "close_drawer"):
        return {j.name: j.closed for j in f.joints}
    if task == "turn_on_faucet":
        j = f.joint("handle")
        return {j.name: j.value_at(0.5)}
    if task == "turn_on_microwave":
        j = f.joint("on_flag")
        return {j.name: j.opened}
    if task == "turn_on_stove":
        j = f.joint(f"knob{info['knob']}")
        return {j.name: 1.0}
    raise AssertionError(task)
