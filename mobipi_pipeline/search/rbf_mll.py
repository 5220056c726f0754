"""The search's GP fit with the marginal likelihood's gradient written out, for BoTorch's ``fit_gpytorch_mll``.

For ``SingleTaskGP``'s default model on n observations (``RBFKernel``, one lengthscale l_k per input and no
output scale; ``ConstantMean`` c; homoskedastic noise s on the standardised outcome y), gpytorch's exact
marginal log likelihood is

    log p(y) = -1/2 (r^T A^-1 r + log|A| + n log 2 pi),   A = K + s I,  K_ij = exp(-|z_i - z_j|^2 / 2),
                                                          z = x / l,    r = y - c

and its gradient, with alpha = A^-1 r and W = alpha alpha^T - A^-1,

    d/dc = sum(alpha),   d/ds = 1/2 tr W,   d/dl_k = 1/2 sum_ij W_ij K_ij (z_ik - z_jk)^2 / l_k.

Autograd through gpytorch's path differentiates the Cholesky factorisation itself (its backward solves
triangular systems with n right-hand sides): ~32 ms a call at n = 506 on the 2-core CPU. Here one Cholesky
factor and its inverse give both the value and the gradient, 13 ms (``benchmarks/search_speed.py --bo-only``'s
fit seconds). The
priors, the parameter constraints and the 1/n scaling stay gpytorch's own code (``_add_other_terms``), so the
objective is the one BoTorch would minimise, to rounding (``tests/test_rbf_mll.py``), and L-BFGS-B, its
bounds, retries and warnings stay BoTorch's.
"""

from __future__ import annotations

import math

import torch
from gpytorch.kernels.kernel import sq_dist
from linear_operator.utils.cholesky import psd_safe_cholesky


def fits_closed_form(gp) -> bool:
    """True for the GP this module writes out: gpytorch's ``RBFKernel`` (no batch shape, one lengthscale per
    input, no output scale, every input), ``ConstantMean``, a ``GaussianLikelihood``, no input transform."""
    from gpytorch.kernels import RBFKernel
    from gpytorch.likelihoods import GaussianLikelihood
    from gpytorch.means import ConstantMean

    cov, mean = gp.covar_module, gp.mean_module
    return (type(cov) is RBFKernel and type(mean) is ConstantMean and cov.active_dims is None
            and type(gp.likelihood) is GaussianLikelihood and getattr(gp, "input_transform", None) is None
            and cov.lengthscale.dim() == 2 and cov.lengthscale.shape[0] == 1 and mean.constant.numel() == 1
            and gp.likelihood.noise.numel() == 1 and gp.train_targets.dim() == 1)


class _RBFLogLik(torch.autograd.Function):
    """log p(y) for (lengthscale (1, d), noise (1,), constant ()), inputs X (n, d) and targets y (n,); the
    backward returns the gradient computed in the forward."""

    @staticmethod
    def forward(ctx, lengthscale, noise, constant, X, y):
        n = y.shape[-1]
        Z = X / lengthscale
        K = sq_dist(Z, Z).div_(-2).exp_()              # gpytorch's RBFKernel.forward, op for op
        A = K.clone()
        A.diagonal().add_(noise.reshape(()))
        L = psd_safe_cholesky(A)                        # linear_operator's jitter on failure, as gpytorch
        r = (y - constant)[:, None]
        alpha = torch.cholesky_solve(r, L)
        value = -0.5 * ((r * alpha).sum() + 2.0 * torch.log(torch.diagonal(L)).sum() + n * math.log(2 * math.pi))
        W = torch.cholesky_inverse(L).neg_()
        tr_W = (alpha * alpha).sum() + torch.diagonal(W).sum()
        M = W.addmm_(alpha, alpha.T).mul_(K)            # W o K, W = alpha alpha^T - A^-1
        # sum_ij M_ij (z_ik - z_jk)^2 = 2 sum_i z_ik^2 (M 1)_i - 2 z_k^T M z_k (M symmetric), on centred z
        Zc = Z - Z.mean(0)
        g_ls = 2.0 * ((Zc * Zc * M.sum(1)[:, None]).sum(0) - (Zc * (M @ Zc)).sum(0))
        ctx.save_for_backward(0.5 * g_ls.reshape(lengthscale.shape) / lengthscale,
                              (0.5 * tr_W).reshape(noise.shape), alpha.sum().reshape(constant.shape))
        return value

    @staticmethod
    def backward(ctx, grad):
        g_ls, g_noise, g_c = ctx.saved_tensors
        return grad * g_ls, grad * g_noise, grad * g_c, None, None


def closed_form_closure(mll):
    """A closure for ``fit_gpytorch_mll(mll, closure=...)``: the negated MLL of ``mll`` (an
    ``ExactMarginalLogLikelihood`` of a model ``fits_closed_form`` accepts) with the priors and the 1/n scaling
    gpytorch adds, its gradient from ``_RBFLogLik``; BoTorch's ``ForwardBackwardClosure`` over the parameters
    that need gradients, in BoTorch's order."""
    from botorch.optim.closures import ForwardBackwardClosure
    from botorch.optim.utils import get_parameters

    gp = mll.model
    if not fits_closed_form(gp):
        raise TypeError("closed_form_closure needs SingleTaskGP's plain RBF model (see fits_closed_form)")
    X, y = gp.train_inputs[0], gp.train_targets

    def loss(**kwargs):
        res = _RBFLogLik.apply(gp.covar_module.lengthscale, gp.likelihood.noise, gp.mean_module.constant, X, y)
        res = mll._add_other_terms(res, (X,))
        return -res.div(y.shape[-1])

    return ForwardBackwardClosure(forward=loss, parameters=get_parameters(mll, requires_grad=True))


def fit_mll(mll) -> None:
    """``fit_gpytorch_mll(mll)`` (BoTorch's L-BFGS-B, bounds and retries), with ``closed_form_closure`` where
    ``fits_closed_form`` accepts the model and BoTorch's autograd closure otherwise."""
    from botorch.fit import fit_gpytorch_mll

    fit_gpytorch_mll(mll, closure=closed_form_closure(mll) if fits_closed_form(mll.model) else None)
