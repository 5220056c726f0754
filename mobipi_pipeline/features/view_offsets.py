"""The base offsets at which a bank's first views are rendered besides the recorded pose (an extension).

K_id compares a candidate view's DINO patches with each bank image's patches at the same grid position. A bank
of first frames taken exactly at the training-relative pose lines its patch grid up with a candidate's only at
that pose: 1-2 cm or degrees off, the image moves by a fraction of a 14 px patch and K falls, so K's maximum is a
spike narrower than the policy's basin (``docs/design/score.md``). Rendering each demo's first view also a
little off the pose, and scoring a demo by the best of its views, widens the peak to the offsets' size. The
policy saw such views in training too: its random shift and crop augmentations move the image by a few pixels.
"""

from __future__ import annotations

import math

import numpy as np

from mobipi_pipeline.errors import InputError


def view_offsets(radius_cm: float, radius_deg: float) -> np.ndarray:
    """(J, 3) offsets (forward m, left m, yaw rad): the recorded pose, then +-``radius_cm`` along the base's
    forward and left axes and +-``radius_deg`` in yaw (J = 7); the pose alone (J = 1) when both are 0."""
    if radius_cm < 0 or radius_deg < 0 or radius_cm > 10 or radius_deg > 10:
        raise InputError(f"bank view offsets must lie in [0, 10] cm and deg, got {radius_cm} cm / {radius_deg} deg")
    rows = [(0.0, 0.0, 0.0)]
    r, a = radius_cm / 100.0, math.radians(radius_deg)
    if r > 0:
        rows += [(r, 0.0, 0.0), (-r, 0.0, 0.0), (0.0, r, 0.0), (0.0, -r, 0.0)]
    if a > 0:
        rows += [(0.0, 0.0, a), (0.0, 0.0, -a)]
    return np.asarray(rows)
