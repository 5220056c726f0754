"""A closed-form stand-in for K(p) with a known optimum, for benchmarks of the optimiser alone: a narrow peak of
1.0 at (1.0, 0.5, yaw 0) (Gaussian in position with 2 sigma^2 = 0.02 m^2, cos in yaw) and a weaker second mode
of 0.6 at (3.0, 2.0), zero elsewhere, on a 4 m x 3 m floor with the start heading 0.3 rad."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

FLOOR = (0.0, 0.0, 4.0, 3.0)
START_YAW = 0.3
OPTIMUM = np.array([1.0, 0.5, 0.0])


def narrow_peak_score(poses: np.ndarray) -> SimpleNamespace:
    """(n, 3) poses -> an object with ``scores`` (n,) in [0, 1] and ``codes`` (n,) zeros, as ``PoseScorer``."""
    P = np.asarray(poses, dtype=float)
    s = np.exp(-((P[:, 0] - 1.0) ** 2 + (P[:, 1] - 0.5) ** 2) / 0.02) * np.cos(P[:, 2]) \
        + 0.6 * np.exp(-((P[:, 0] - 3.0) ** 2 + (P[:, 1] - 2.0) ** 2) / 0.05)
    return SimpleNamespace(scores=np.clip(s, 0.0, None), codes=np.zeros(len(P), int))
