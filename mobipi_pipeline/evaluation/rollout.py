"""Rollout evaluator: ``evaluate(checkpoint, task, scene, base_poses, seeds) -> per-episode records``.

Episodes run in ``spawn`` worker processes (MuJoCo/EGL break under fork), one torch thread each; every worker
loads the checkpoint and builds each scene's env once. A record: task, scene, episode index, seed, base pose,
whether the start pose collides, success, steps, final fixture state (JSON), seconds, and a video path when
videos are asked for. The policy is sampled with a generator seeded by the episode seed, so a record depends
only on (checkpoint, scene, pose, seed).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from mobipi_pipeline.errors import InputError
from mobipi_pipeline.parallel import worker_init

_CACHE: dict = {}


@dataclass(frozen=True)
class Deferred:
    """A base pose chosen only when the evaluation gets to its episode: ``choose()`` returns ``(pose, extra)``
    (``extra``: a dict merged into the record). ``evaluate`` runs the choices in the main process while the
    pool's workers roll out the episodes queued before them, so a slow choice (a pose search) overlaps them."""
    choose: Callable[[], tuple]


@dataclass(frozen=True)
class Episode:
    index: int
    scene_json: str
    scene: str
    pose: tuple[float, float, float]
    seed: int
    extra: tuple = ()
    start: tuple | None = None          # mobile episode: drive from here to ``pose`` first
    occupancy: str | None = None        # occupancy.npz to plan on (mobile episodes)


def _policy(path: str, task: str, device: str):
    key = ("policy", path, device)
    if key not in _CACHE:
        from mobipi_pipeline.policies.checkpoint import load_policy

        _CACHE[key] = policy = load_policy(path, task=task, device=device)
        if hasattr(policy, "close"):  # another library's policy server: ended as this worker exits
            from multiprocessing.util import Finalize

            Finalize(policy, policy.close, exitpriority=10)
    return _CACHE[key]


def _release_servers() -> None:
    """End the policy servers this process started (another library's policies): an evaluation in this process
    leaves none behind it."""
    for k in [k for k in _CACHE if k[0] == "policy" and hasattr(_CACHE[k], "close")]:
        _CACHE.pop(k).close()


def _env(scene_json: str, task: str, size: int):
    key = ("env", hash(scene_json), task, size)
    if key not in _CACHE:
        from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
        from mobipi_pipeline.sim.scene_spec import SceneSpec

        for k in [k for k in _CACHE if k[0] == "env"]:
            _CACHE.pop(k).close()  # one env at a time per worker
        _CACHE[key] = KitchenTaskEnv(SceneSpec.from_json(scene_json), task, camera_names=(), use_camera_obs=False,
                                     camera_size=size)
    return _CACHE[key]


def run_episode(checkpoint: str, task: str, ep: Episode, max_steps: int | None, video_dir: str | None,
                device: str = "cpu") -> dict:
    from mobipi_pipeline.policies.runner import runner_for
    from mobipi_pipeline.sim.observations import object_state, robot_observation

    t0 = time.perf_counter()
    policy = _policy(checkpoint, task, device)
    size = int(policy.meta.get("camera_size") or policy.cfg.encoder.image_size)
    env = _env(ep.scene_json, task, size)
    horizon = int(max_steps or env.task.horizon)  # recorded in every record, an unreachable episode's too
    nav = {}
    if ep.start is None:
        env.reset_episode(ep.seed, base_pose=np.asarray(ep.pose))
        collides = bool(env.base_pose_collides(np.asarray(ep.pose)))
    else:
        env.reset_episode(ep.seed, base_pose=np.asarray(ep.start))
        nav = navigate(env, ep)
        collides = nav["nav_collision"]
        if nav["nav_unreachable"]:  # an unreachable choice is a failed episode, not a skipped one
            return _record(task, ep, env, collides, False, 0, horizon, None, t0, nav)
    runner = runner_for(policy, device)
    runner.reset(ep.seed, env.episode_info)
    frames = []
    success, steps = False, 0
    for steps in range(1, horizon + 1):
        obs = None  # a frame no plan will read is not rendered (``PolicyRunner.needs_observation``)
        if video_dir or runner.needs_observation():
            obs = robot_observation(env, policy.cameras, size)
            if getattr(policy, "needs_object_state", False):  # (a robomimic policy's object-state)
                obs["object-state"] = object_state(env)
        if video_dir:
            frames.append(np.concatenate([obs[f"{c}_image"] for c in policy.cameras], axis=1))
        env.step_policy_action(runner.act(obs))
        if env._check_success():
            success = True
            break
    video = None
    if video_dir:
        video = str(write_video(frames, Path(video_dir) / f"{task}_{ep.scene}_ep{ep.index:04d}_seed{ep.seed}.mp4"))
    return _record(task, ep, env, collides, success, steps, horizon, video, t0, nav)


def navigate(env, ep: Episode) -> dict:
    """Plan on the occupancy grid from the start pose to the chosen pose and drive there."""
    from mobipi_pipeline.nav.drive import plan_and_drive

    out = {"start_x": ep.start[0], "start_y": ep.start[1], "start_yaw": ep.start[2], "nav_unreachable": False,
           "nav_collision": False, "nav_steps": 0, "nav_length": 0.0}
    nav = plan_and_drive(env, ep.occupancy, ep.start, ep.pose)
    if nav.unreachable:
        p = env.base_pose()
        out.update(nav_unreachable=True, nav_error=nav.error, reached_x=p[0], reached_y=p[1], reached_yaw=p[2])
        return out
    r = nav.drive
    out.update(nav_collision=r.collided, nav_steps=r.steps, nav_length=nav.plan_length, reached_x=float(r.reached[0]),
               reached_y=float(r.reached[1]), reached_yaw=float(r.reached[2]), nav_position_error=r.position_error)
    return out


def _record(task, ep, env, collides, success, steps, max_steps, video, t0, nav) -> dict:
    fx, fy, fyaw = (float(v) for v in env.base_pose())
    rec = {"final_base_x": fx, "final_base_y": fy, "final_base_yaw": fyaw,
           "task": task, "scene": ep.scene, "episode": ep.index, "seed": ep.seed,
           "base_x": float(ep.pose[0]), "base_y": float(ep.pose[1]), "base_yaw": float(ep.pose[2]),
           "start_collision": collides, "success": bool(success), "steps": int(steps),
           "max_steps": int(max_steps),
           "final_state": json.dumps({k: round(v, 5) for k, v in env.fixture_state().items()}, sort_keys=True),
           "episode_info": json.dumps(env.episode_info, sort_keys=True), "seconds": time.perf_counter() - t0,
           "video": video, **nav}
    rec.update(dict(ep.extra))
    return rec


def write_video(frames, path: Path, fps: int = 20) -> Path:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames:
        vw.write(np.ascontiguousarray(f[..., ::-1]))
    vw.release()
    tmp.replace(path)
    return path


def _run(args):
    return run_episode(*args)


def _per_episode(value, n: int, what: str) -> list:
    """``value`` as one entry per episode: a list or tuple as given (its length checked), else repeated."""
    if not isinstance(value, (list, tuple)):
        return [value] * n
    if len(value) != n:
        raise InputError(f"{len(value)} {what} for {n} base poses")
    return list(value)


def evaluate(checkpoint, task: str, scene, base_poses, seeds, workers: int = 1, max_steps: int | None = None,
             video_dir=None, extra=None, progress: bool = True, device: str = "cpu", start_poses=None,
             occupancy=None) -> list[dict]:
    """One record per (pose, seed) pair, in input order. ``scene``: a key or a ``SceneSpec`` (or a list of
    either, one per episode); ``extra``: optional per-episode dicts merged into the records; ``device``: where
    each worker runs the policy (``cpu`` or ``cuda``). With ``start_poses`` (one per episode) and ``occupancy``
    (an occupancy.npz, or a list of them, one per episode) the robot first navigates from the start pose to the
    base pose on the grid, and the policy starts wherever the drive ended (a ``None`` entry: no drive).
    ``checkpoint`` and ``max_steps`` may also be lists, one per episode (policies of several kinds in one pool).
    ``base_poses`` may hold ``Deferred`` entries: their episodes are queued after the others and each pose is
    chosen when the queue reaches it."""
    from tqdm import tqdm

    from mobipi_pipeline.policies.checkpoint import check_task, read_policy_meta
    from mobipi_pipeline.scene_registry import load_scene

    entries = list(base_poses) if isinstance(base_poses, (list, tuple)) else []
    if not any(isinstance(p, Deferred) for p in entries):  # plain poses: an (n, 3) array or one (x, y, yaw)
        entries = list(np.asarray(base_poses, dtype=float).reshape(-1, 3))
    deferred = [isinstance(p, Deferred) for p in entries]
    n = len(entries)
    ckpts = [str(Path(c).expanduser().resolve()) for c in _per_episode(checkpoint, n, "checkpoints")]
    steps = _per_episode(max_steps, n, "step limits")
    for c in sorted(set(ckpts)):
        check_task(c, read_policy_meta(c), task)
    seeds = np.broadcast_to(np.asarray(seeds, dtype=np.int64), (n,))
    scenes = _per_episode(scene, n, "scenes")
    extras = _per_episode(extra if extra is not None else {}, n, "extra dicts")
    specs = {}

    def spec_of(i):
        sc = scenes[i]
        if isinstance(sc, str):
            specs.setdefault(sc, load_scene(sc))
            return specs[sc]
        return sc

    def job(i):
        more = {}
        if deferred[i]:
            p, more = entries[i].choose()
        else:
            p = entries[i]
        p = np.asarray(p, dtype=float).reshape(-1)
        if p.shape != (3,):
            raise InputError(f"base pose {i} has shape {p.shape}, expected (x, y, yaw)")
        spec = spec_of(i)
        start = None if start_poses is None else start_poses[i]
        st = None if start is None else tuple(map(float, np.asarray(start, float)[:3]))
        occ = occupancy[i] if isinstance(occupancy, (list, tuple)) else occupancy
        ep = Episode(i, spec.to_json(), spec.key, tuple(map(float, p)), int(seeds[i]),
                     tuple(sorted({**extras[i], **more}.items())), st, None if occ is None else str(occ))
        return (ckpts[i], task, ep, steps[i], None if video_dir is None else str(video_dir), device)

    # deferred choices last; grouped by scene so each worker rebuilds its env rarely
    order = sorted(range(n), key=lambda i: (deferred[i], spec_of(i).key, i))
    jobs = (job(i) for i in order)  # lazy: Pool.imap's feeder thread makes each job as the queue takes it
    bar = tqdm(total=n, desc=f"eval {task}", unit="ep", disable=not progress)
    records = []
    if workers > 1:
        pool = mp.get_context("spawn").Pool(workers, initializer=worker_init)
        try:
            for rec in pool.imap_unordered(_run, jobs, chunksize=1):
                records.append(rec)
                bar.update(1)
                bar.set_postfix(success=f"{np.mean([r['success'] for r in records]):.0%}")
        except BaseException:
            pool.terminate()
            raise
        # a graceful shutdown: Pool.__exit__'s terminate() relies on SIGTERM, and an idle worker that ignores it
        # (inherited SIG_IGN) hung the join forever once the drain of the task queue had eaten its sentinel
        pool.close()
        pool.join()
    else:
        try:
            for j in jobs:
                records.append(_run(j))
                bar.update(1)
        finally:
            _release_servers()
    bar.close()
    return sorted(records, key=lambda r: r["episode"])


def write_records(records: list[dict], path) -> Path:
    """Records as a parquet table, written atomically."""
    import pandas as pd

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    pd.DataFrame.from_records(records).to_parquet(tmp, index=False)
    tmp.replace(path)
    return path
