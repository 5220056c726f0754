"""The trust-region refinement: its region grows after gains and shrinks after misses within its bounds, its poses
stay inside the region, and after BO it climbs a spike narrower than the compass's first step (the shape of K at
the training-relative pose) from a pose on the broad ridge around it."""

from types import SimpleNamespace

import numpy as np
import pytest

import mobipi_pipeline.search.trust_region as tr
from mobipi_pipeline.search.bayes_opt import bayes_opt_search, pose_bounds
from mobipi_pipeline.search.closed_form import FLOOR, START_YAW
from mobipi_pipeline.search.trust_region import TrustRegion

PEAK = np.array([1.0, 0.5, 0.1])


def spike_score(poses):
    """A ridge of 0.7 (10 cm, 0.3 rad wide) with a spike of 0.3 more on it: 1.5 cm and 1.5 deg wide."""
    P = np.asarray(poses, float)
    d2 = ((P[:, :2] - PEAK[:2]) ** 2).sum(1)
    dyaw = P[:, 2] - PEAK[2]
    s = 0.7 * np.exp(-d2 / 0.02 - (dyaw / 0.3) ** 2) \
        + 0.3 * np.exp(-d2 / (2 * 0.015 ** 2) - dyaw ** 2 / (2 * np.radians(1.5) ** 2))
    return SimpleNamespace(scores=s, codes=np.zeros(len(P), int))


def _region(step=(0.1, 0.1, 0.1), observations=None):
    return TrustRegion(np.full(3, 0.5), 0.5, np.asarray(step), np.random.default_rng(0), observations)


def test_the_region_grows_after_gains_and_shrinks_after_misses():
    r = _region()
    assert r.length == tr.LENGTH_INIT
    for k in range(1, tr.SUCCESS_TOLERANCE + 1):  # gains in a row: the incumbent moves, then the region doubles
        r._round = np.full((2, 3), 0.5 + 0.01 * k)
        r.tell(np.array([0.0, 0.5 + 0.1 * k]))
    assert r.length == min(2 * tr.LENGTH_INIT, tr.LENGTH_MAX)
    assert r.best_s == pytest.approx(0.5 + 0.1 * tr.SUCCESS_TOLERANCE)
    np.testing.assert_allclose(r.best_x, 0.5 + 0.01 * tr.SUCCESS_TOLERANCE)
    grown = r.length
    for _ in range(tr.FAILURE_TOLERANCE):
        r._round = np.zeros((2, 3))
        r.tell(np.array([0.0, r.best_s + tr.MIN_GAIN / 2]))  # a gain below MIN_GAIN is none
    assert r.length == grown / 2
    for _ in range(40):
        r.tell(np.array([0.0, 0.0]))
    assert r.length == tr.LENGTH_MIN
    for _ in range(40):
        r._round = np.full((1, 3), 0.5)
        r.tell(np.array([r.best_s + 1.0]))
    assert r.length == tr.LENGTH_MAX


def test_proposals_stay_inside_the_region():
    rng = np.random.default_rng(1)
    X = rng.uniform(0.3, 0.7, size=(200, 3))
    S = spike_score(X).scores
    r = _region(step=(0.05, 0.05, 0.05), observations=lambda: (X, S))
    r.best_x, r.best_s = X[np.argmax(S)], float(S.max())
    for length in (1.0, 0.25):
        r.length = length
        P = r.propose(5)
        lo, hi = r._box()
        assert P.shape == (5, 3) and np.all(P >= lo - 1e-12) and np.all(P <= hi + 1e-12)
        assert np.all(hi - lo <= 2 * length * 0.05 + 1e-12)
        assert len({p.tobytes() for p in P}) == 5
    # too few observations near the incumbent for a GP: uniform picks in the region, still inside it
    r.best_x = np.array([0.95, 0.95, 0.95])
    P = r.propose(5)
    lo, hi = r._box()
    assert np.all(P >= lo) and np.all(P <= hi)


def test_after_bo_the_trust_region_climbs_a_spike_narrower_than_the_first_step():
    bounds = pose_bounds(FLOOR, START_YAW)
    kw = dict(gp_device="cpu", acquisition="greedy_ucb", refine=15, refine_method="trust_region")
    r = bayes_opt_search(spike_score, bounds, 300, 4, 5, seed=1, **kw)
    again = bayes_opt_search(spike_score, bounds, 300, 4, 5, seed=1, **kw)
    np.testing.assert_array_equal(r.poses, again.poses)
    assert r.method == "bo_greedy_ucb+trust_region" and len(r.scores) == 300 + 20 + 75
    assert r.scores[r.iteration <= 4].max() < 0.85  # BO alone stays on the ridge
    assert r.best_score > 0.97 and np.linalg.norm(r.best_pose[:2] - PEAK[:2]) < 0.01


def test_an_unknown_refinement_is_refused():
    with pytest.raises(ValueError, match="refine_method must be one of compass, trust_region"):
        bayes_opt_search(spike_score, pose_bounds(FLOOR, START_YAW), 10, 1, 5, seed=0, refine=1, refine_method="nm")
