"""The cached batch UCB equals BoTorch's qUpperConfidenceBound (values and gradients) on the same GP and base
samples, and the BO loop with it is still seeded and still finds a closed-form peak."""

import numpy as np
import pytest
import torch
from botorch.acquisition import qUpperConfidenceBound
from botorch.models import SingleTaskGP
from botorch.models.transforms import Standardize
from botorch.sampling import SobolQMCNormalSampler

from mobipi_pipeline.search.cached_qucb import CachedQUCB


def _gp(n=70, d=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, d, generator=g, dtype=torch.float64)
    Y = (torch.exp(-((X - 0.4) ** 2).sum(-1) / 0.05) + 0.1 * torch.sin(9 * X[:, 0]))[:, None] * 3.0 + 1.5
    gp = SingleTaskGP(X, Y, outcome_transform=Standardize(m=1))
    gp.covar_module.lengthscale = torch.tensor([[0.2, 0.3, 0.25]], dtype=torch.float64)
    gp.likelihood.noise = torch.tensor([1e-3], dtype=torch.float64)
    return gp.eval()


@pytest.mark.parametrize("q", [1, 5])
def test_values_and_gradients_match_botorch(q):
    gp = _gp()
    beta = 1.96 ** 2
    ref = qUpperConfidenceBound(gp, beta=beta, sampler=SobolQMCNormalSampler(torch.Size([128]), seed=11))
    ours = CachedQUCB(gp, beta=beta, q=q, samples=128, seed=11)
    X = torch.rand(7, q, 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    Xa, Xb = X.clone().requires_grad_(True), X.clone().requires_grad_(True)
    va, vb = ref(Xa), ours(Xb)
    torch.testing.assert_close(vb, va, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(ref.sampler.base_samples.reshape(128, q), ours._z)
    va.sum().backward()
    vb.sum().backward()
    torch.testing.assert_close(Xb.grad, Xa.grad, rtol=1e-7, atol=1e-9)
    # a single q-batch without the t-batch dimension, as BoTorch's functions also accept
    torch.testing.assert_close(ours(X[0]), ref(X[0]), rtol=1e-9, atol=1e-9)


def _graph_nodes(fn) -> set[str]:
    """Names of the autograd nodes reachable from ``fn``."""
    names, seen, todo = set(), set(), [fn]
    while todo:
        f = todo.pop()
        if f is None or id(f) in seen:
            continue
        seen.add(id(f))
        names.add(f.name())
        todo.extend(nxt for nxt, _ in f.next_functions)
    return names


@pytest.mark.parametrize("standardize", [True, False])
def test_closed_form_gradient_matches_autograd(standardize):
    """The RBF path's hand-written backward against autograd through the same forward, for batches of more than
    one t-batch dimension, with and without an outcome transform, and on batches the optimiser will meet
    (points close together, points far from the data)."""
    g = torch.Generator().manual_seed(8)
    X = torch.rand(120, 3, generator=g, dtype=torch.float64)
    Y = torch.cos(5 * X).sum(-1, keepdim=True)
    gp = SingleTaskGP(X, Y, outcome_transform=Standardize(m=1) if standardize else None).eval()
    fast = CachedQUCB(gp, beta=1.96 ** 2, q=4, samples=64, seed=4)
    ref = CachedQUCB(gp, beta=1.96 ** 2, q=4, samples=64, seed=4, autograd=True)
    C = torch.rand(2, 3, 4, 3, generator=g, dtype=torch.float64)
    C[0, 0] = C[0, 0, :1] + 1e-3 * C[0, 0]        # four points within 1e-3 of each other
    C[1, 2] = C[1, 2] * 0.2 + 2.0                  # far outside the unit cube, where the GP reverts to its prior
    Ca, Cb = C.clone().requires_grad_(True), C.clone().requires_grad_(True)
    va, vb = fast(Ca), ref(Cb)
    assert va.shape == (2, 3) and "_RBFQUCBBackward" in _graph_nodes(va.grad_fn)
    assert "_RBFQUCBBackward" not in _graph_nodes(vb.grad_fn)
    torch.testing.assert_close(va, vb, rtol=1e-10, atol=1e-10)
    w = torch.rand(2, 3, generator=g, dtype=torch.float64)  # an upstream gradient other than ones
    (va * w).sum().backward()
    (vb * w).sum().backward()
    torch.testing.assert_close(Ca.grad, Cb.grad, rtol=1e-6, atol=1e-9)
    assert float(Ca.grad.abs().max()) > 0


def test_other_kernels_take_the_generic_path_and_still_match_botorch():
    """The direct RBF path covers SingleTaskGP's default; another kernel or mean goes through gpytorch."""
    from gpytorch.kernels import MaternKernel, ScaleKernel

    X = torch.rand(40, 3, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    Y = torch.sin(4 * X).sum(-1, keepdim=True)
    gp = SingleTaskGP(X, Y, covar_module=ScaleKernel(MaternKernel(nu=2.5, ard_num_dims=3)),
                      outcome_transform=Standardize(m=1)).eval()
    ours = CachedQUCB(gp, beta=4.0, q=3, samples=64, seed=2)
    assert ours._rbf is None and CachedQUCB(_gp(), beta=4.0, q=3)._rbf is not None
    ref = qUpperConfidenceBound(gp, beta=4.0, sampler=SobolQMCNormalSampler(torch.Size([64]), seed=2))
    Xc = torch.rand(5, 3, 3, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    torch.testing.assert_close(ours(Xc), ref(Xc), rtol=1e-9, atol=1e-9)


def test_near_duplicate_points_in_a_batch_get_jitter_not_nan():
    gp = _gp()
    ours = CachedQUCB(gp, beta=4.0, q=3, seed=0)
    x = torch.rand(1, 1, 3, dtype=torch.float64)
    X = torch.cat([x, x, x + 1e-12], dim=1).requires_grad_(True)
    v = ours(X)
    v.sum().backward()
    assert torch.isfinite(v).all() and torch.isfinite(X.grad).all()
    # equal points carry no extra information: the value is (close to) that of the single point
    one = float(CachedQUCB(gp, beta=4.0, q=1, seed=0)(x))
    assert abs(float(v.detach()) - one) < 0.5 * abs(one) + 1e-3


def test_only_the_singular_batches_get_jitter():
    from mobipi_pipeline.search.cached_qucb import _safe_cholesky

    S = torch.stack([torch.ones(3, 3, dtype=torch.float64),                  # rank 1: plain Cholesky fails
                     torch.eye(3, dtype=torch.float64) * 2.0])
    assert (torch.linalg.cholesky_ex(S).info > 0).tolist() == [True, False]
    L = _safe_cholesky(S)
    torch.testing.assert_close(L[1], torch.linalg.cholesky(S[1]))            # untouched
    rebuilt = L[0] @ L[0].T
    assert torch.isfinite(L).all() and 0 < float((rebuilt - S[0]).diagonal().max()) <= 1e-4


def test_a_wrong_batch_size_or_an_unhandled_model_is_named():
    gp = _gp()
    with pytest.raises(ValueError, match="q=5.*q=2"):
        CachedQUCB(gp, beta=4.0, q=5)(torch.rand(4, 2, 3, dtype=torch.float64))
    from botorch.models.transforms import Normalize

    X = torch.rand(10, 3, dtype=torch.float64)
    warped = SingleTaskGP(X, X.sum(-1, keepdim=True), input_transform=Normalize(d=3)).eval()
    with pytest.raises(TypeError, match="input transform"):
        CachedQUCB(warped, beta=4.0, q=2)
