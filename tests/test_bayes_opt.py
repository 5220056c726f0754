"""The BO loop's cost controls on a closed-form score: conditioning the GP on a subset of the initial design,
and refitting the hyperparameters only after the observations have grown."""

from types import SimpleNamespace

import numpy as np
import pytest

from mobipi_pipeline.search.bayes_opt import bayes_opt_search, pose_bounds


def _peak(P):
    s = np.exp(-((P[:, 0] - 1.0) ** 2 + (P[:, 1] - 0.6) ** 2) / 0.1) * np.cos(P[:, 2] - 0.2)
    return SimpleNamespace(scores=np.clip(s, 0, None), codes=np.zeros(len(P), int))


BOUNDS = pose_bounds((0.0, 0.0, 3.0, 2.0), 0.0)


def test_a_conditioning_set_larger_than_the_design_changes_nothing():
    a = bayes_opt_search(_peak, BOUNDS, n_init=40, iterations=3, batch=4, seed=1, condition_points=None)
    b = bayes_opt_search(_peak, BOUNDS, n_init=40, iterations=3, batch=4, seed=1, condition_points=1000)
    np.testing.assert_array_equal(a.poses, b.poses)


def test_a_conditioning_subset_is_seeded_and_still_finds_the_peak():
    runs = [bayes_opt_search(_peak, BOUNDS, n_init=80, iterations=4, batch=4, seed=2, condition_points=40)
            for _ in range(2)]
    np.testing.assert_array_equal(runs[0].poses, runs[1].poses)
    r = runs[0]
    assert len(r.poses) == 80 + 16
    full = bayes_opt_search(_peak, BOUNDS, n_init=80, iterations=4, batch=4, seed=2, condition_points=None)
    assert not np.array_equal(full.poses[80:], r.poses[80:])  # the subset really changed the GP
    # conditioned on half the design (its best 5 + 35 random), BO's own picks still beat the design's best
    assert r.scores[80:].max() > r.scores[:80].max() + 0.05


def test_the_search_reports_its_seconds_by_part():
    r = bayes_opt_search(_peak, BOUNDS, n_init=30, iterations=2, batch=3, seed=0, refine=1)
    parts = {k: v for k, v in r.extra.items() if k.startswith("seconds_")}
    assert set(parts) == {"seconds_score", "seconds_fit", "seconds_acquisition"}
    assert all(v >= 0 for v in parts.values()) and parts["seconds_fit"] > 0 and parts["seconds_acquisition"] > 0
    assert sum(parts.values()) <= r.seconds + 1e-3


def test_the_acquisition_iteration_cap_reaches_l_bfgs_b():
    kw = dict(n_init=40, iterations=3, batch=4, seed=3)
    free = bayes_opt_search(_peak, BOUNDS, **kw)
    np.testing.assert_array_equal(free.poses, bayes_opt_search(_peak, BOUNDS, acq_maxiter=10_000, **kw).poses)
    capped = bayes_opt_search(_peak, BOUNDS, acq_maxiter=1, **kw)  # one step from each raw-sample start
    np.testing.assert_array_equal(capped.poses[:40], free.poses[:40])
    assert not np.array_equal(capped.poses[40:], free.poses[40:])
    for bad in (0, -5):
        with pytest.raises(ValueError, match="acq_maxiter must be >= 1"):
            bayes_opt_search(_peak, BOUNDS, acq_maxiter=bad, **kw)


_G = np.array([1.0, 0.6, 0.2])


def _narrow(P):
    """A broad hill with a peak 3 cm / 3 deg wide on top of it, at ``_G`` (as K near a training pose)."""
    d2 = (P[:, 0] - _G[0]) ** 2 + (P[:, 1] - _G[1]) ** 2
    dy2 = (P[:, 2] - _G[2]) ** 2
    s = 0.5 * np.exp(-d2 / 0.5 - dy2 / 0.5) + 0.5 * np.exp(-d2 / (2 * 0.03**2) - dy2 / (2 * 0.05**2))
    return SimpleNamespace(scores=s, codes=np.zeros(len(P), int))


def test_the_compass_refinement_climbs_a_narrow_peak():
    bo = bayes_opt_search(_narrow, BOUNDS, n_init=40, iterations=1, batch=5, seed=1)
    r = bayes_opt_search(_narrow, BOUNDS, n_init=40, iterations=1, batch=5, seed=1, refine=12)
    n = len(bo.poses)
    np.testing.assert_array_equal(r.poses[:n], bo.poses)  # refinement only appends
    assert len(r.poses) == n + 12 * 5 and set(r.iteration[n:]) == set(range(2, 14))
    assert np.hypot(*(bo.best_pose[:2] - _G[:2])) > 0.05  # BO alone stops on the hill's flank
    assert np.hypot(*(r.best_pose[:2] - _G[:2])) < 0.01 and abs(r.best_pose[2] - _G[2]) < np.radians(1.0)
    # a refinement pose is an earlier pose moved along one axis, or (pattern and diagonal moves) along several
    # by at most four first steps (24 cm, 24 deg) each
    axis = 0
    for i in range(n, len(r.poses)):
        d = np.abs(r.poses[:i] - r.poses[i])
        moved = (d > 1e-9).sum(1)
        axis += bool((moved == 1).any())
        assert (d <= np.array([0.24, 0.24, np.radians(24.0)]) + 1e-9).all(1).any(), i
    assert axis >= 0.6 * (len(r.poses) - n)


def _slope(P):
    """K rising along x towards x = 2.8 m (a long flank)."""
    return SimpleNamespace(scores=1.0 - 0.2 * np.abs(P[:, 0] - 2.8), codes=np.zeros(len(P), int))


def test_pattern_moves_outrun_the_compass_on_a_slope():
    # a compass moves the incumbent one 6 cm step a round at most (6 rounds: 36 cm); repeating, then doubling, a
    # move that gained covers more ground in the same rounds
    bo = bayes_opt_search(_slope, BOUNDS, n_init=2, iterations=0, batch=5, seed=0)
    r = bayes_opt_search(_slope, BOUNDS, n_init=2, iterations=0, batch=5, seed=0, refine=6)
    assert bo.best_pose[0] < 1.5  # the flank's foot, far from its top
    assert r.best_pose[0] - bo.best_pose[0] > 0.5


def test_a_search_that_scores_nothing_returns_a_pose_that_passed_the_most_checks():
    # no pose sees the target (K = 0 everywhere): the choice is the first pose outside collision, not pose 0
    def nothing(P):
        codes = np.where(P[:, 0] < 1.5, -2, -1)  # the room's left half is in collision, the right half blind
        return SimpleNamespace(scores=np.zeros(len(P)), codes=codes)

    r = bayes_opt_search(nothing, BOUNDS, n_init=12, iterations=1, batch=3, seed=0, refine=1)
    assert r.best_score == 0.0 and r.best_pose[0] >= 1.5
    assert r.poses[0][0] < 1.5  # pose 0, the old choice, is in collision


_HIGH, _LOW = np.array([1.0, 0.6, 0.0]), np.array([1.15, 0.7, 0.3])


def _two_modes(P):
    """K near a training pose in turn_on_stove's test-2: a narrow peak of 0.85 at ``_HIGH`` and a broader mode
    of 0.75 18 cm / 17 deg away at ``_LOW``, with a valley between them."""
    def bump(c, h, sp, sy):
        return h * np.exp(-((P[:, 0] - c[0]) ** 2 + (P[:, 1] - c[1]) ** 2) / (2 * sp**2)
                          - (P[:, 2] - c[2]) ** 2 / (2 * sy**2))
    return SimpleNamespace(scores=np.maximum(bump(_HIGH, 0.85, 0.07, 0.12), bump(_LOW, 0.75, 0.1, 0.2)),
                           codes=np.zeros(len(P), int))


def test_the_refinement_also_climbs_a_mode_that_bo_saw_only_on_its_flank():
    from mobipi_pipeline.search import bayes_opt as B

    lo, hi = BOUNDS[:, 0], BOUNDS[:, 1]
    # BO's observations: the low mode's top, and one pose on the high peak's flank (5 cm off, K 0.60, 0.81 of the best)
    P = np.array([_LOW + [0.01, 0.0, 0.02], _HIGH + [0.05, 0.0, 0.05], [2.5, 1.5, 0.5], [0.3, 0.3, -1.0]])
    X = (P - lo) / (hi - lo)
    reached = {}
    for starts in (1, 3):
        hist = ([X], [_two_modes(P).scores], [np.zeros(len(P))], [np.zeros(len(P), int)])
        assert hist[1][0][0] > hist[1][0][1]  # the low mode holds the best observation
        B._refine(_two_modes, lo, hi, hist, 12, 5, np.random.default_rng(0), 1, None, 0.5, starts=starts)
        S = np.concatenate(hist[1])
        assert len(S) == len(P) + 12 * 5
        best = lo + np.concatenate(hist[0])[np.argmax(S)] * (hi - lo)
        reached[starts] = (S.max(), np.hypot(*(best[:2] - _HIGH[:2])))
    assert reached[1][0] < 0.76 and reached[1][1] > 0.1       # one start climbs only the mode it starts in
    assert reached[3][0] > 0.84 and reached[3][1] < 0.02      # starts from distinct modes find the peak


def test_refine_starts_are_distinct_modes():
    from mobipi_pipeline.search.bayes_opt import refine_starts

    X = np.array([[0.5, 0.5, 0.5], [0.51, 0.5, 0.5], [0.7, 0.5, 0.5], [0.2, 0.2, 0.2], [0.9, 0.9, 0.9]])
    S = np.array([0.9, 0.89, 0.8, 0.7, 0.0])
    step = np.full(3, 0.02)
    # the second best is a neighbour of the best (half a step away): skipped; a zero score never starts
    assert refine_starts(X, S, step, 3) == [0, 2, 3]
    assert refine_starts(X, S, step, 5) == [0, 2, 3]
    assert refine_starts(X, np.zeros(5), step, 3) == [0]
    # a mode far below the best (under 3/4 of it) gets no compass of its own
    assert refine_starts(X, np.array([0.9, 0.89, 0.8, 0.6, 0.0]), step, 3) == [0, 2]
