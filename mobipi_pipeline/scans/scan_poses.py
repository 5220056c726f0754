"""Scan camera poses: N random collision-free base positions x 4 cameras (reference scan pattern).

Heights 3.0, 2.1, 1.2, 0.3 m, tilted 30 and 15 deg down (upper two) and 15 and 30 deg up (lower two), one
heading per position. Poses are camera-to-world 4x4 matrices in OpenGL axes (x right, y up, looking along -z),
which is also nerfstudio's convention.

Headings (``heading``): ``"random"`` is the reference's (uniform positions and headings). ``"fixtures"`` walks
along the fixtures, as a person scanning a kitchen does: the k-th position stands 0.5-2 m in front of the k-th
fixture of a seeded shuffle (up to 0.4 m to the side), facing it (+- 20 deg), so every fixture is seen up close. With few positions the difference decides what the splat knows: smoke's 8 random headings
faced bare walls in 7 of 8 positions on test-0 (a one-wall kitchen), so the counters were seen from one
position only.
"""

from __future__ import annotations

import math

import numpy as np

from mobipi_pipeline.errors import unknown_choice
from mobipi_pipeline.sim.footprint import footprint_free
from mobipi_pipeline.sim.geometry import local_to_world_xy
from mobipi_pipeline.sim.scene_spec import SceneSpec

HEIGHTS = (3.0, 2.1, 1.2, 0.3)
TILTS_DEG = (-30.0, -15.0, 15.0, 30.0)  # negative = looking down
HEADINGS = ("random", "fixtures")
# the base cameras' height and tilt (sim/camera_rig.py: agentview_* at 1.95 m, looking 32.5 deg down)
BASE_CAMERA_VIEW = (1.95, -32.5)
AIM_JITTER_DEG = 20.0
STANDOFF_M = (0.5, 2.0)  # how far in front of a fixture's front a "fixtures" scan position stands
LATERAL_M = 0.4


def camera_to_world(position, yaw: float, pitch: float) -> np.ndarray:
    """c2w of a camera at ``position`` looking along heading ``yaw`` tilted by ``pitch`` (up positive)."""
    f = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    up = np.cross(right, f)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = right, up, -f
    T[:3, 3] = position
    return T


def _random_candidates(spec: SceneSpec, rng: np.random.Generator, n: int = 256) -> np.ndarray:
    """(n, 3) base poses uniform on the floor and in heading (the reference's)."""
    return rng.uniform([0.0, 0.0, -math.pi], [spec.width, spec.depth, math.pi], size=(n, 3))


def _candidates_facing(fixture, rng: np.random.Generator, n: int = 64) -> np.ndarray:
    """(n, 3) base poses ``STANDOFF_M`` in front of ``fixture``'s front, up to ``LATERAL_M`` to its side, facing
    it within ``AIM_JITTER_DEG``."""
    local = np.column_stack([rng.uniform(-LATERAL_M, LATERAL_M, size=n), -rng.uniform(*STANDOFF_M, size=n)])
    xy = local_to_world_xy((fixture.x, fixture.y), fixture.yaw, local)
    yaw = fixture.yaw + math.pi / 2 + np.radians(AIM_JITTER_DEG) * rng.uniform(-1.0, 1.0, size=n)
    return np.column_stack([xy, yaw])


def scan_poses(spec: SceneSpec, positions: int, seed: int, heading: str = "random", base_camera: bool = False,
               max_tries: int = 200_000) -> tuple[np.ndarray, np.ndarray]:
    """(camera-to-world matrices (cN, 4, 4), base poses (N, 3)) for ``positions`` random free base positions,
    c = 4 cameras a position, 5 with ``base_camera`` (a fifth at the base cameras' height and tilt)."""
    if heading not in HEADINGS:
        raise unknown_choice("scan heading", heading, HEADINGS)
    if heading == "fixtures" and not spec.fixtures:
        heading = "random"
    rng = np.random.default_rng([int(seed), 0x5CA7])
    bases: list = []
    tries = 0
    # "fixtures": each fixture's turn, in a seeded order (the random pattern draws as it always has)
    order = rng.permutation(len(spec.fixtures)) if heading == "fixtures" else None
    while len(bases) < positions and tries < max_tries:
        if order is not None:
            batch = _candidates_facing(spec.fixtures[order[(tries // 64) % len(order)]], rng)
            ok = footprint_free(spec, batch, margin=0.05)
            tries += 64
            bases.extend(batch[ok][:1])  # a fixture with no free spot in front of it loses its turn
        else:
            batch = _random_candidates(spec, rng)
            tries += len(batch)
            ok = footprint_free(spec, batch, margin=0.05)
            bases.extend(batch[ok][: positions - len(bases)])
    if len(bases) < positions:
        raise RuntimeError(f"scene {spec.key}: found only {len(bases)} free scan positions")
    bases = np.asarray(bases)
    rig = list(zip(HEIGHTS, TILTS_DEG)) + ([BASE_CAMERA_VIEW] if base_camera else [])
    mats = [camera_to_world((b[0], b[1], h), b[2], math.radians(t)) for b in bases for h, t in rig]
    return np.asarray(mats), bases
