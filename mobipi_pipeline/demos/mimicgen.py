"""MimicGen-style demonstration generation (Mandlekar et al., 2023), implemented for our kitchens.

Mechanism:
1. *Source demos*: the scripted waypoint expert (``scripted_expert``) from the task's training base pose; each
   is split into object-centric subtasks at its segment labels: subtask 0 = approach + contact, subtask 1 =
   interact + retreat. Per step we keep the end-effector pose reached and the gripper command.
2. *Generation* in a new scene (a training layout with a fresh style and a fresh fixture state): for each
   subtask, pick a source demo (nearest object pose in the robot's base frame, random among the top k, as
   MimicGen's ``nearest_neighbor_object`` strategy), transform its end-effector poses into the new object frame
   (``T_new @ inv(T_src) @ T_eef``), interpolate from the current pose to the segment's first pose, and replay
   the poses through the OSC controller (pose error -> delta action) with optional action noise.
3. Keep only successful episodes; their observations are rendered by replaying the recorded simulator states.
4. *Mobile demos* (``mobile=True``, for the ``bc_with_nav`` baseline): each attempt first places the robot at
   a seeded start pose (the benchmark's start-pose constraints), plans a path to the training pose on the
   layout's occupancy grid and drives it with the base controller; the manipulation follows from wherever the
   base stopped. Actions are then 10-D: arm (7) + base inputs (3), the arm part zero while driving and the
   base part zero while manipulating.

Every attempt is seeded by (seed, attempt index), attempts are assigned to scenes round-robin and results are
kept in attempt order, so the output does not depend on the number of worker processes.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import time
from dataclasses import dataclass, field

import numpy as np

from mobipi_pipeline.demos.frames import eef_pose_world, object_frame, base_frame
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.demos.scripted_expert import POS_SCALE, ROT_SCALE, _axis_angle, run_expert
from mobipi_pipeline.parallel import worker_init
from mobipi_pipeline.sim.scene_spec import SceneSpec
from mobipi_pipeline.sim.style import DEMO_STYLE_RANGE, make_style

OBS_CAMERAS = ("agentview_left", "agentview_right", "robot0_eye_in_hand")
SUBTASK_OF_SEGMENT = {"approach": 0, "contact": 0, "interact": 1, "retreat": 1}


@dataclass
class SourceDemo:
    demo_id: int
    scene: str
    episode_seed: int
    object_T: np.ndarray            # (4, 4) world
    object_in_base: np.ndarray      # (4, 4)
    eef: np.ndarray                 # (T, 4, 4) world pose the controller was commanded to at each step
    grip: np.ndarray                # (T,)
    subtasks: list[tuple[int, int]]  # [start, end) step ranges


@dataclass
class GeneratedEpisode:
    attempt: int
    scene: str
    layout_seed: int
    style_seed: int
    episode_seed: int
    success: bool
    actions: np.ndarray
    states: np.ndarray
    episode_info: dict
    spec_json: str
    model_xml: str = ""
    obs: dict[str, np.ndarray] = field(default_factory=dict)
    datagen: dict[str, np.ndarray] = field(default_factory=dict)
    seconds: float = 0.0


# --------------------------------------------------------------------------------------------------------
def _env(spec: SceneSpec, task: str, camera_size: int = 128, render: bool = False):
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv

    return KitchenTaskEnv(spec, task, camera_names=[], camera_size=camera_size, has_offscreen_renderer=render)


def collect_source_demos(task: str, specs: list[SceneSpec], num: int = 3, seed: int = 0) -> list[SourceDemo]:
    """Scripted source demos from the training base pose, cycling through ``specs``; failures are skipped."""
    out: list[SourceDemo] = []
    attempt = 0
    while len(out) < num and attempt < 4 * num:
        spec = specs[attempt % len(specs)]
        env = _env(spec, task)
        ep_seed = 10_000 * (seed + 1) + attempt
        env.reset_episode(ep_seed)
        obj = object_frame(spec, task, env.fixture_state(), env.episode_info)
        obj_b = np.linalg.inv(base_frame(env)) @ obj
        # MimicGen replays controller *targets*, not reached poses (reached poses stop short wherever contact
        # pushes back, e.g. a spring-loaded button): target = pose before the step (+) the commanded delta
        eefs, grips = [], []
        prev = [eef_pose_world(env)]

        def record(e, a):
            eefs.append(commanded_target(e, prev[0], a))
            grips.append(a[6])
            prev[0] = eef_pose_world(e)

        res = run_expert(env, on_step=record)
        env.close()
        attempt += 1
        if not res.success:
            continue
        labels = [SUBTASK_OF_SEGMENT[s] for s in res.segments]
        first_interact = labels.index(1) if 1 in labels else len(labels)
        out.append(SourceDemo(len(out), spec.key, ep_seed, obj, obj_b, np.asarray(eefs), np.asarray(grips),
                              [(0, first_interact), (first_interact, len(labels))]))
    if not out:
        raise RuntimeError(f"{task}: the scripted expert produced no successful source demo")
    return out


def _rotvec_matrix(v: np.ndarray) -> np.ndarray:
    ang = float(np.linalg.norm(v))
    if ang < 1e-12:
        return np.eye(3)
    k = v / ang
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


def commanded_target(env, eef_before: np.ndarray, action: np.ndarray) -> np.ndarray:
    """World pose the OSC controller was asked to reach by ``action`` from ``eef_before`` (base-frame deltas)."""
    Rb = base_frame(env)[:3, :3]
    T = np.eye(4)
    T[:3, 3] = eef_before[:3, 3] + Rb @ (np.asarray(action[:3]) * POS_SCALE)
    T[:3, :3] = Rb @ _rotvec_matrix(np.asarray(action[3:6]) * ROT_SCALE) @ Rb.T @ eef_before[:3, :3]
    return T


def _pose_action(env, target: np.ndarray, grip: float, R_ref_base: np.ndarray | None = None) -> np.ndarray:
    """Delta OSC action (base frame) that drives the end effector towards the world pose ``target``."""
    base = base_frame(env)
    cur = eef_pose_world(env)
    Rb = base[:3, :3]
    dpos = Rb.T @ (target[:3, 3] - cur[:3, 3])
    a_pos = np.clip(dpos / POS_SCALE, -1, 1)
    R_err = (Rb.T @ target[:3, :3]) @ (Rb.T @ cur[:3, :3]).T
    a_rot = np.clip(_axis_angle(R_err) / ROT_SCALE, -1, 1)
    return np.concatenate([a_pos, a_rot, [grip]])


def _interpolate(a: np.ndarray, b: np.ndarray, n: int) -> list[np.ndarray]:
    """Poses from a to b (exclusive of a, inclusive of b): linear in position, slerp on the rotation."""
    out = []
    aa = _axis_angle(a[:3, :3].T @ b[:3, :3])
    for k in range(1, n + 1):
        t = k / n
        T = np.eye(4)
        T[:3, :3] = a[:3, :3] @ _rotvec_matrix(t * aa)
        T[:3, 3] = (1 - t) * a[:3, 3] + t * b[:3, 3]
        out.append(T)
    return out


def _choose_source(sources: list[SourceDemo], obj_in_base: np.ndarray, rng: np.random.Generator, k: int = 3) -> SourceDemo:
    def dist(s: SourceDemo) -> float:
        dp = np.linalg.norm(s.object_in_base[:3, 3] - obj_in_base[:3, 3])
        R = s.object_in_base[:3, :3].T @ obj_in_base[:3, :3]
        return float(dp + 0.2 * np.linalg.norm(_axis_angle(R)))

    ranked = sorted(sources, key=dist)[:k]
    return ranked[int(rng.integers(len(ranked)))]


def attempt_seeds(seed: int, attempt: int) -> tuple[int, int]:
    """(style seed, episode seed) of an attempt; styles come from the demo range, disjoint from test scenes."""
    rng = np.random.default_rng([int(seed), int(attempt), 0xDE705])
    return int(rng.integers(*DEMO_STYLE_RANGE)), int(rng.integers(0, 2**31 - 1))


def generate_attempt(task: str, base_spec_json: str, attempt: int, seed: int, sources: list[SourceDemo],
                     action_noise: float = 0.05, interp_steps: int = 5, render: bool = True,
                     camera_size: int = 128, horizon: int = 500, occupancy_npz: str | None = None) -> GeneratedEpisode:
    """One MimicGen attempt in the layout of ``base_spec_json`` with a fresh style; see the module docstring.
    With ``occupancy_npz`` (the layout's occupancy grid) the attempt is a mobile one: navigation first."""
    t0 = time.perf_counter()
    base = SceneSpec.from_json(base_spec_json)
    style_seed, ep_seed = attempt_seeds(seed, attempt)
    spec = SceneSpec.from_dict({**base.to_dict(), "style_seed": style_seed, "style": make_style(style_seed)})
    rng = np.random.default_rng([int(seed), int(attempt), 0x6E7])
    env = _env(spec, task, camera_size, render=render)
    try:
        env.reset_episode(ep_seed)
        info = dict(env.episode_info)
        states = [env.sim.get_state().flatten()]
        actions, targets, eefs, chosen, bounds = [], [], [], [], []
        mobile = occupancy_npz is not None
        nav = {}
        if mobile:
            nav = _navigate_recorded(env, spec, task, seed, attempt, occupancy_npz, states, actions, targets, eefs)
            if nav["unreachable"]:
                return GeneratedEpisode(attempt=attempt, scene=base.key, layout_seed=base.layout_seed, style_seed=style_seed,
                                        episode_seed=ep_seed, success=False, actions=np.zeros((0, 10), np.float32),
                                        states=np.asarray(states[:-1]), episode_info=info, spec_json=spec.to_json(),
                                        seconds=time.perf_counter() - t0)
        obj = object_frame(spec, task, env.fixture_state(), info)
        obj_b = np.linalg.inv(base_frame(env)) @ obj
        success = False

        def act(target, grip):
            nonlocal success
            a = _pose_action(env, target, grip)
            if action_noise > 0:
                a[:6] = np.clip(a[:6] + rng.normal(0.0, action_noise, 6), -1, 1)
            env.step_arm(a)
            actions.append((np.r_[a, 0.0, 0.0, 0.0] if mobile else a).astype(np.float32))
            targets.append(target)
            eefs.append(eef_pose_world(env))
            states.append(env.sim.get_state().flatten())
            success = success or env._check_success()

        for sub in range(2):
            src = _choose_source(sources, obj_b, rng)
            chosen.append(src.demo_id)
            a, b = src.subtasks[sub]
            if b <= a:
                continue
            rel = obj @ np.linalg.inv(src.object_T)
            seg = [rel @ T for T in src.eef[a:b]]
            start = len(actions)
            horizon_left = horizon + nav.get("steps", 0)
            for T in _interpolate(eef_pose_world(env), seg[0], interp_steps):
                if len(actions) >= horizon_left:
                    break
                act(T, src.grip[a])
            for T, g in zip(seg, src.grip[a:b]):
                if len(actions) >= horizon_left:
                    break
                act(T, g)
            bounds.append((start, len(actions)))
        success = bool(env._check_success())  # final state decides (e.g. gripper away from the button)
        ep = GeneratedEpisode(attempt=attempt, scene=base.key, layout_seed=base.layout_seed, style_seed=style_seed,
                              episode_seed=ep_seed, success=success,
                              actions=np.asarray(actions, np.float32).reshape(-1, 10 if mobile else 7),
                              states=np.asarray(states[:-1]), episode_info=info, spec_json=spec.to_json())
        ep.datagen = {
            "source_demo_ids": np.asarray(chosen, np.int64),
            "subtask_boundaries": np.asarray(bounds, np.int64).reshape(-1, 2),
            "object_pose": obj.astype(np.float64),
            "target_pose": np.asarray(targets, np.float64).reshape(-1, 4, 4),
            "eef_pose": np.asarray(eefs, np.float64).reshape(-1, 4, 4),
            "gripper_action": ep.actions[:, 6:7].copy(),
            "seeds": np.asarray([seed, attempt, style_seed, ep_seed], np.int64),
        }
        if mobile:
            ep.datagen["navigation"] = np.asarray([*nav["start"], nav["steps"], nav["position_error"]], np.float64)
        if success and render:
            ep.obs = render_observations(env, ep.states, camera_size)
            ep.model_xml = env.model_xml()
        ep.seconds = time.perf_counter() - t0
        return ep
    finally:
        env.close()


def _navigate_recorded(env, spec, task, seed, attempt, occupancy_npz, states, actions, targets, eefs) -> dict:
    """The navigation segment of a mobile demo: a seeded start pose, a planned path to the training pose and
    the drive, every step recorded as a 10-D action (arm part zero)."""
    from mobipi_pipeline.nav.drive import plan_and_drive
    from mobipi_pipeline.sim.start_poses import sample_start_pose
    from mobipi_pipeline.sim.tasks import training_base_pose

    goal = training_base_pose(spec, task)
    start = sample_start_pose(spec, task, seed=int(seed), episode=int(attempt))
    env.set_base_pose(start)
    states[0] = env.sim.get_state().flatten()

    def record(full):
        actions.append(np.r_[np.zeros(7), env.base_part(full)].astype(np.float32))
        targets.append(eef_pose_world(env))
        eefs.append(eef_pose_world(env))
        states.append(env.sim.get_state().flatten())

    nav = plan_and_drive(env, occupancy_npz, start, goal, on_step=record)
    if nav.unreachable:
        return {"unreachable": True, "start": start, "steps": 0, "position_error": float("nan")}
    r = nav.drive
    return {"unreachable": False, "start": start, "steps": r.steps + 5, "position_error": r.position_error,
            "collided": r.collided}


def render_observations(env, states: np.ndarray, camera_size: int = 128) -> dict[str, np.ndarray]:
    """Observations at each recorded state (``sim.observations.robot_observation``) stacked over time."""
    from mobipi_pipeline.sim.observations import robot_observation

    frames = []
    for s in states:
        env.sim.set_state_from_flattened(s)
        env.sim.forward()
        frames.append(robot_observation(env, OBS_CAMERAS, camera_size))
    return {k: np.stack([f[k] for f in frames]) for k in frames[0]}


# --------------------------------------------------------------------------------------------------------
def _run(args):
    return generate_attempt(*args)


@dataclass
class GenerationReport:
    task: str
    episodes: list[GeneratedEpisode]
    attempts: int
    successes: int
    seconds: float
    sources: list[SourceDemo]

    @property
    def success_rate(self) -> float:
        return self.successes / max(self.attempts, 1)


def generate_demos(task: str, specs: list[SceneSpec], num: int, seed: int = 0, workers: int = 1,
                   action_noise: float = 0.05, camera_size: int = 128, max_attempts: int | None = None,
                   num_sources: int = 3, progress: bool = True, occupancy: dict[str, str] | None = None,
                   horizon: int | None = None) -> GenerationReport:
    """``num`` successful demos of ``task`` spread round-robin over the training layouts ``specs``.

    ``occupancy`` (scene key -> occupancy.npz of that layout) makes them mobile demos (navigation from a
    seeded start pose, then the manipulation; see the module docstring), ``horizon`` 800 steps by default."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    sources = collect_source_demos(task, specs, num_sources, seed)
    max_attempts = max_attempts or max(4 * num, num + 8)
    spec_json = [s.to_json() for s in specs]
    if occupancy is not None:
        missing = [s.key for s in specs if s.key not in occupancy]
        if missing:
            raise InputError(f"mobile demos need an occupancy grid for every layout; missing for {missing}")
    occ = [None if occupancy is None else str(occupancy[s.key]) for s in specs]
    horizon = horizon or (800 if occupancy is not None else 500)
    kept: list[GeneratedEpisode] = []
    attempts = 0
    bar = tqdm(total=num, desc=f"mimicgen {task}", unit="demo", disable=not progress)
    ctx = mp.get_context("spawn")
    pool = ctx.Pool(workers, initializer=worker_init) if workers > 1 else None
    try:
        while len(kept) < num and attempts < max_attempts:
            batch = min(max(workers, num - len(kept)), max_attempts - attempts)
            jobs = [(task, spec_json[(attempts + i) % len(specs)], attempts + i, seed, sources, action_noise, 5, True,
                     camera_size, horizon, occ[(attempts + i) % len(specs)]) for i in range(batch)]
            # in attempt order (imap keeps it), so the kept demos do not depend on the worker count; the bar
            # moves with every attempt rather than once per batch
            for ep in (pool.imap(_run, jobs) if pool else map(_run, jobs)):
                attempts += 1
                if ep.success and len(kept) < num:
                    kept.append(ep)
                    bar.update(1)
                bar.set_postfix(attempts=attempts, rate=f"{len(kept) / max(attempts, 1):.0%}")
    except BaseException:
        if pool:  # interrupted or failed: stop the workers now rather than wait for their episodes
            pool.terminate()
            pool = None
        raise
    finally:
        bar.close()
        if pool:
            pool.close()
            pool.join()
    return GenerationReport(task=task, episodes=kept, attempts=attempts, successes=len(kept),
                            seconds=time.perf_counter() - t0, sources=sources)


def episode_attrs(ep: GeneratedEpisode) -> dict:
    return {"scene": ep.scene, "layout_seed": ep.layout_seed, "style_seed": ep.style_seed,
            "episode_seed": ep.episode_seed, "attempt": ep.attempt, "episode_info": json.dumps(ep.episode_info)}
