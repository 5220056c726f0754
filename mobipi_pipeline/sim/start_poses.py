"""Seeded start poses for mobile episodes (reference constraints, ../shared/guide/reference-facts.md, "Tasks").

Candidates lie on a 0.2 m grid (aligned to the floor's corner) with headings every 30 deg and must be
within 3 m of the task's training pose, have the robot footprint inside the floor and free of fixtures, have
a straight collision-free sweep to the training pose, and see the training pose inside +-37.5 deg of their
heading. We also drop candidates closer than ``min_distance`` (0.5 m) so every episode needs some driving.
A start pose is drawn from the candidates by a generator seeded with (seed, episode index), so every method
sees the same starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mobipi_pipeline.sim.footprint import footprint_free, initial_fixture_state, sweep_free
from mobipi_pipeline.sim.geometry import wrap_angle
from mobipi_pipeline.sim.scene_spec import SceneSpec
from mobipi_pipeline.sim.tasks import get_task, training_base_pose


@dataclass(frozen=True)
class StartPoseConstraints:
    grid: float = 0.20
    heading_step_deg: float = 30.0
    max_distance: float = 3.0
    min_distance: float = 0.5
    cone_half_angle_deg: float = 37.5
    footprint_margin: float = 0.02
    sweep_step: float = 0.05


DEFAULT_CONSTRAINTS = StartPoseConstraints()


def candidate_start_poses(spec: SceneSpec, task: str, c: StartPoseConstraints = DEFAULT_CONSTRAINTS) -> np.ndarray:
    """All candidate start poses (N, 3) of a scene and task, in a fixed order."""
    return _candidates_cached(spec.to_json(), task, c)


@lru_cache(maxsize=64)
def _candidates_cached(spec_json: str, task: str, c: StartPoseConstraints) -> np.ndarray:
    spec = SceneSpec.from_json(spec_json)
    get_task(task)
    goal = training_base_pose(spec, task)
    state = initial_fixture_state(spec, task)
    xs = np.arange(c.grid / 2, spec.width, c.grid)
    ys = np.arange(c.grid / 2, spec.depth, c.grid)
    headings = np.deg2rad(np.arange(0.0, 360.0, c.heading_step_deg))
    X, Y, H = np.meshgrid(xs, ys, headings, indexing="ij")
    poses = np.stack([X.ravel(), Y.ravel(), wrap_angle(H.ravel())], 1)
    d = np.hypot(poses[:, 0] - goal[0], poses[:, 1] - goal[1])
    poses = poses[(d <= c.max_distance) & (d >= c.min_distance)]
    bearing = np.arctan2(goal[1] - poses[:, 1], goal[0] - poses[:, 0])
    poses = poses[np.abs(wrap_angle(bearing - poses[:, 2])) <= math.radians(c.cone_half_angle_deg)]
    poses = poses[footprint_free(spec, poses, fixture_state=state, margin=c.footprint_margin)]
    if len(poses):
        poses = poses[sweep_free(spec, poses, goal, step=c.sweep_step, fixture_state=state, margin=0.0)]
    poses = np.round(poses, 6)
    poses.setflags(write=False)
    return poses


def sample_start_pose(spec: SceneSpec, task: str, seed: int, episode: int,
                      c: StartPoseConstraints = DEFAULT_CONSTRAINTS) -> np.ndarray:
    """The start pose of episode ``episode`` under ``seed`` (same inputs -> same pose)."""
    return sample_start_poses(spec, task, seed, [episode], c)[0]


def sample_start_poses(spec: SceneSpec, task: str, seed: int, episodes,
                       c: StartPoseConstraints = DEFAULT_CONSTRAINTS) -> np.ndarray:
    """Start poses (N, 3) of episodes ``range(episodes)`` (an int) or of the given episode indices."""
    cands = candidate_start_poses(spec, task, c)
    if len(cands) == 0:
        raise RuntimeError(f"scene {spec.key}, task {task}: no start pose satisfies the constraints")
    indices = range(episodes) if isinstance(episodes, int) else episodes
    picks = [int(np.random.default_rng([int(seed), int(e), 0x57A27]).integers(len(cands))) for e in indices]
    return np.array(cands[picks])
