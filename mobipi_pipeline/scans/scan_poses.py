"""Scan camera poses: N random collision-free base positions x 4 cameras (reference scan pattern).

Heights 3.0, 2.1, 1.2, 0.3 m, tilted 30 and 15 deg down (upper two) and 15 and 30 deg up (lower two), one
random heading per position. Poses are camera-to-world 4x4 matrices in OpenGL axes (x right, y up, looking
along -z), which is also nerfstudio's convention.
"""

from __future__ import annotations

import math

import numpy as np

from mobipi_pipeline.sim.footprint import footprint_free
from mobipi_pipeline.sim.scene_spec import SceneSpec

HEIGHTS = (3.0, 2.1, 1.2, 0.3)
TILTS_DEG = (-30.0, -15.0, 15.0, 30.0)  # negative = looking down


def camera_to_world(position, yaw: float, pitch: float) -> np.ndarray:
    """c2w of a camera at ``position`` looking along heading ``yaw`` tilted by ``pitch`` (up positive)."""
    f = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    up = np.cross(right, f)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = right, up, -f
    T[:3, 3] = position
    return T


def scan_poses(spec: SceneSpec, positions: int, seed: int, max_tries: int = 200_000) -> tuple[np.ndarray, np.ndarray]:
    """(camera-to-world matrices (4N, 4, 4), base poses (N, 3)) for ``positions`` random free base positions."""
    rng = np.random.default_rng([int(seed), 0x5CA7])
    bases = []
    tries = 0
    while len(bases) < positions and tries < max_tries:
        batch = rng.uniform([0.0, 0.0, -math.pi], [spec.width, spec.depth, math.pi], size=(256, 3))
        tries += len(batch)
        ok = footprint_free(spec, batch, margin=0.05)
        bases.extend(batch[ok][: positions - len(bases)])
    if len(bases) < positions:
        raise RuntimeError(f"scene {spec.key}: found only {len(bases)} free scan positions")
    bases = np.asarray(bases)
    mats = [camera_to_world((b[0], b[1], h), b[2], math.radians(t)) for b in bases for h, t in zip(HEIGHTS, TILTS_DEG)]
    return np.asarray(mats), bases
