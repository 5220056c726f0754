"""The greedy batch UCB: its posterior is BoTorch's GP posterior, the extended factor equals a fresh one, each
pick after the first sees the variance of the GP conditioned on the picks before it, the shortlist changes no
batch, and the BO loop with it is seeded and finds the closed-form score's narrow peak."""

import numpy as np
import pytest
import torch
from botorch.models import SingleTaskGP
from botorch.models.transforms import Standardize

import mobipi_pipeline.search.greedy_ucb as greedy
from mobipi_pipeline.search.bayes_opt import bayes_opt_search, pose_bounds
from mobipi_pipeline.search.closed_form import FLOOR, OPTIMUM, START_YAW, narrow_peak_score
from mobipi_pipeline.search.greedy_ucb import GPHyper, GreedyUCB, candidates


def _data(n=80, d=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, d, generator=g, dtype=torch.float64)
    Y = torch.exp(-((X - 0.4) ** 2).sum(-1) / 0.05) * 3.0 + 1.5 + 0.2 * torch.sin(9 * X[:, 0])
    return X, Y


def _gp(X, Y):
    gp = SingleTaskGP(X, Y[:, None], outcome_transform=Standardize(m=1))
    gp.covar_module.lengthscale = torch.tensor([[0.2, 0.3, 0.25]], dtype=torch.float64)
    gp.likelihood.noise = torch.tensor([1e-3], dtype=torch.float64)
    return gp.eval()


def _posterior(sel: GreedyUCB, C):
    """(mean, variance) in the outcome's own units, as BoTorch's posterior reports them."""
    h = sel._hyper
    Kc = sel._k(C / h.lengthscale, sel._X)
    mu = h.mean + Kc @ sel._alpha
    V = Kc @ sel._Linv_t
    return mu, 1.0 - (V * V).sum(-1)


def test_posterior_matches_botorch():
    X, Y = _data()
    gp = _gp(X, Y)
    sel = GreedyUCB(1.96)
    sel.condition(X, Y, GPHyper(gp))
    C = torch.rand(50, 3, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    mu, s2 = _posterior(sel, C)
    post = gp.posterior(C)
    sd, m = gp.outcome_transform.stdvs.reshape(()), gp.outcome_transform.means.reshape(())
    torch.testing.assert_close(mu * sd + m, post.mean[:, 0], rtol=1e-8, atol=1e-8)
    torch.testing.assert_close(s2 * sd**2, post.variance[:, 0], rtol=1e-6, atol=1e-9)


def test_extended_factor_equals_a_fresh_one():
    X, Y = _data(n=220)
    hyper = GPHyper(_gp(X[:60], Y[:60]))
    grown = GreedyUCB(1.96)
    for n in (60, 65, 70, 90, 220):  # rows appended at the end, as the BO observations are (the last past the
        grown.condition(X[:n], Y[:n], hyper)  # room the factor's buffers were made with, 60 + 64 rows)
    fresh = GreedyUCB(1.96)
    fresh.condition(X, Y, hyper)
    torch.testing.assert_close(grown._L, fresh._L, rtol=1e-9, atol=1e-10)
    torch.testing.assert_close(grown._Linv_t, fresh._Linv_t, rtol=1e-7, atol=1e-8)
    torch.testing.assert_close(grown._alpha, fresh._alpha, rtol=1e-7, atol=1e-7)
    torch.testing.assert_close(grown._Linv_t32, fresh._Linv_t.to(torch.float32))
    # a new fit (another hyperparameter object), or rows that are not an extension, refactorise
    other = GPHyper(_gp(X[:60], Y[:60]))
    grown.condition(X.flip(0), Y.flip(0), other)
    fresh.condition(X.flip(0), Y.flip(0), other)
    torch.testing.assert_close(grown._L, fresh._L)


def test_picks_follow_the_gp_conditioned_on_the_earlier_picks():
    """Pick 2 is the UCB maximiser of the GP that also holds pick 1 (at any value: the believer's mean is the
    GP's own, and the variance does not depend on the value)."""
    X, Y = _data()
    gp = _gp(X, Y)
    hyper = GPHyper(gp)
    C = torch.rand(300, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    sel = GreedyUCB(1.96)
    sel.condition(X, Y, hyper)
    picks = sel.propose(C, 3)
    assert len(set(picks)) == 3
    mu0, s20 = _posterior(sel, C)
    assert picks[0] == int(torch.argmax(mu0 + 1.96 * s20.clamp_min(0).sqrt()))
    # the GP with pick 1 added (noise as for data); its mean at C must stay mu0 if pick 1's y is mu's own value
    j = picks[0]
    sd, m = Y.std(), Y.mean()
    y1 = (mu0[j] * sd + m).reshape(1)
    both = GreedyUCB(1.96)
    X1, Y1 = torch.cat([X, C[j:j + 1]]), torch.cat([Y, y1])
    both.condition(X1, Y1, hyper)
    # the standardisation moves with the extra value; compare the variance, which is scale-free here
    _, s21 = _posterior(both, C)
    ucb1 = mu0 + 1.96 * s21.clamp_min(0).sqrt()
    ucb1[j] = -torch.inf
    assert picks[1] == int(torch.argmax(ucb1))


def test_shortlist_changes_no_batch(monkeypatch):
    X, Y = _data()
    gp = _gp(X, Y)
    C = torch.rand(400, 3, generator=torch.Generator().manual_seed(9), dtype=torch.float64)
    batches = []
    for m in (2, 8, 64, 10_000):
        monkeypatch.setattr(greedy, "SHORTLIST", m)
        sel = GreedyUCB(1.96)
        sel.condition(X, Y, GPHyper(gp))
        batches.append(sel.propose(C, 5))
    assert all(b == batches[-1] for b in batches), batches


def test_candidates_perturb_distinct_modes_inside_the_box():
    rng = np.random.default_rng(0)
    X = np.array([[0.5, 0.5, 0.5], [0.51, 0.5, 0.5], [0.9, 0.1, 0.5], [0.0, 1.0, 0.0]])
    S = np.array([1.0, 0.99, 0.5, 0.4])
    C = candidates(rng, X, S, np.array([0.1, 0.1, 0.1]), n_global=10, starts=3, scales=(0.5,), per_scale=200)
    assert C.shape == (10 + 3 * 200, 3) and C.min() >= 0.0 and C.max() <= 1.0
    local = C[10:].reshape(3, 200, 3).mean(1)
    # the second-best pose is a neighbour of the best (inside one lengthscale), so the starts are 0, 2 and 3
    np.testing.assert_allclose(local[0], X[0], atol=0.02)
    np.testing.assert_allclose(local[1], X[2], atol=0.03)


def test_bo_loop_is_seeded_and_finds_the_narrow_peak():
    bounds = pose_bounds(FLOOR, START_YAW)
    a = bayes_opt_search(narrow_peak_score, bounds, 200, 3, 5, seed=3, gp_device="cpu", acquisition="greedy_ucb")
    b = bayes_opt_search(narrow_peak_score, bounds, 200, 3, 5, seed=3, gp_device="cpu", acquisition="greedy_ucb")
    np.testing.assert_array_equal(a.poses, b.poses)
    assert a.method == "bo_greedy_ucb" and len(a.scores) == 200 + 15
    # the narrow peak of 1.0 (the second mode is 0.6), from an initial design whose best is 0.795 (BoTorch's qUCB
    # stays there at the paper's 2,500 + 100 x 5): within a couple of centimetres
    r = bayes_opt_search(narrow_peak_score, bounds, 1000, 30, 5, seed=3, gp_device="cpu", acquisition="greedy_ucb")
    assert r.scores[:1000].max() < 0.8 and r.best_score > 0.99
    assert np.linalg.norm(r.best_pose[:2] - OPTIMUM[:2]) < 0.03


def test_unknown_acquisition_is_refused():
    with pytest.raises(ValueError, match="acquisition must be one of qucb, greedy_ucb"):
        bayes_opt_search(narrow_peak_score, pose_bounds(FLOOR, START_YAW), 10, 1, 5, seed=0, acquisition="ei")
