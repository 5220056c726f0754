"""The closed-form marginal likelihood is BoTorch's objective: the same value and gradient as the autograd closure
(priors and 1/n included) for 3-D and 4-D GPs, the same fitted hyperparameters, and any other model keeps
BoTorch's own closure."""

import pytest
import torch
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.transforms import Standardize
from botorch.optim.closures import get_loss_closure_with_grads
from botorch.optim.utils import get_parameters
from gpytorch.kernels import RBFKernel, ScaleKernel
from gpytorch.mlls import ExactMarginalLogLikelihood

from mobipi_pipeline.search.rbf_mll import closed_form_closure, fit_mll, fits_closed_form


def _gp(n, d, seed=0, **kwargs):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, d, generator=g, dtype=torch.float64)
    Y = torch.sin(6 * X).sum(-1, keepdim=True) + 0.1 * torch.randn(n, 1, generator=g, dtype=torch.float64)
    return SingleTaskGP(X, Y, outcome_transform=Standardize(m=1), **kwargs)


def _value_and_grads(closure):
    value, grads = closure()
    return float(value.detach()), [g.detach().clone().reshape(-1) for g in grads]


@pytest.mark.parametrize("n,d", [(40, 3), (120, 4)])
def test_value_and_gradient_are_botorchs(n, d):
    gp = _gp(n, d)
    with torch.no_grad():  # away from the initial values, where every lengthscale is the same
        gp.covar_module.raw_lengthscale.copy_(torch.linspace(0.15, 0.6, d, dtype=torch.float64)[None])
        gp.likelihood.noise_covar.raw_noise.fill_(0.02)
        gp.mean_module.raw_constant.fill_(0.3)
    mll = ExactMarginalLogLikelihood(gp.likelihood, gp).train()
    ref_v, ref_g = _value_and_grads(get_loss_closure_with_grads(mll, get_parameters(mll, requires_grad=True)))
    v, g = _value_and_grads(closed_form_closure(mll))
    assert v == pytest.approx(ref_v, rel=1e-12, abs=1e-12)
    assert len(g) == len(ref_g) == 3  # noise, mean, lengthscales: BoTorch's order
    for a, b in zip(g, ref_g):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-11)
        assert b.abs().max() > 1e-4  # a gradient that is zero would agree with anything


def test_fit_reaches_botorchs_hyperparameters():
    fitted = []
    for closed_form in (True, False):
        gp = _gp(150, 3, seed=3)
        mll = ExactMarginalLogLikelihood(gp.likelihood, gp)
        fit_mll(mll) if closed_form else fit_gpytorch_mll(mll)
        fitted.append(torch.cat([gp.covar_module.lengthscale.reshape(-1), gp.likelihood.noise.reshape(-1),
                                 gp.mean_module.constant.reshape(-1)]).detach())
    initial = _gp(150, 3, seed=3).covar_module.lengthscale.reshape(-1).detach()
    assert (fitted[1][:3] - initial).abs().min() > 0.01  # the fit moved every lengthscale
    torch.testing.assert_close(fitted[0], fitted[1], rtol=1e-4, atol=1e-6)


def test_other_models_keep_botorchs_closure():
    gp = _gp(30, 3, covar_module=ScaleKernel(RBFKernel(ard_num_dims=3)))
    assert not fits_closed_form(gp)
    with pytest.raises(TypeError, match="plain RBF"):
        closed_form_closure(ExactMarginalLogLikelihood(gp.likelihood, gp))
    before = gp.covar_module.outputscale.detach().clone()
    fit_mll(ExactMarginalLogLikelihood(gp.likelihood, gp))  # BoTorch's autograd path
    assert not torch.equal(gp.covar_module.outputscale.detach(), before)
    assert fits_closed_form(_gp(30, 3))
