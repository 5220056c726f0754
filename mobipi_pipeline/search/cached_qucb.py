"""BoTorch's MC batch UCB (``qUpperConfidenceBound`` with a ``SobolQMCNormalSampler``) for an exact GP with
fixed hyperparameters, evaluated from a cache of the training side.

The search conditions the GP once per iteration and then evaluates the acquisition some 40-60 times in
L-BFGS-B plus 256 raw samples. BoTorch's generic path rebuilds gpytorch's lazy prediction objects on every
call: ~6.4 ms per forward+backward of 4 restarts x q = 5 on a 2-core CPU at 1,524 training points, and on a
GPU mostly kernel-launch and Python overhead (the whole BO loop was slower on an H100 than on its host's
CPU). Here the training side (Cholesky factor L of K + noise I, L^-1 and alpha = (K + noise I)^-1 (y - m))
is computed once, and each call is a few dense tensor operations:

    mu    = m(X) + K(X, Xt) alpha                 Sigma = K(X, X) - V V^T,  V = K(X, Xt) L^-T
    f_s   = mu + chol(Sigma) z_s                  (z_s: the sampler's Sobol normal base samples)
    value = mean_s max_q [ mean_s' f_s' + sqrt(beta pi / 2) |f_s - mean_s' f_s'| ]   (then the outcome
            transform's affine untransform)

which is BoTorch's definition term by term (``tests/test_cached_qucb.py`` checks the values and gradients
against ``qUpperConfidenceBound`` on the same model and base samples). It is a BoTorch ``AcquisitionFunction``,
so ``optimize_acqf`` drives it unchanged. For the plain RBF GP that the search fits, the gradient is written
out (``_RBFQUCB``) instead of recorded by autograd (``docs/design/search.md``). The gradients agree to ~1e-13,
not to the last bit, and L-BFGS-B can amplify that: some searches propose other poses than through autograd.
"""

from __future__ import annotations

import math

import torch
from botorch.acquisition import AcquisitionFunction
from botorch.utils.sampling import draw_sobol_normal_samples
from botorch.utils.transforms import t_batch_mode_transform

# Cholesky jitter tried in turn for candidate batches whose posterior covariance is numerically singular (two
# nearly equal points in one q-batch); the first value matches linear_operator's default for float64
_JITTER = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4)


def _safe_cholesky(S: torch.Tensor) -> torch.Tensor:
    """Cholesky factors of a batch of PSD matrices; only the batches that fail get jitter on the diagonal.

    The jitter of each batch is found without gradients, then one factorisation of the jittered matrices is
    differentiated (a failed factorisation inside the graph would poison the gradient with NaN even where it
    is masked out).
    """
    L, info = torch.linalg.cholesky_ex(S)
    if not bool((info > 0).any()):
        return L
    with torch.no_grad():
        eye = torch.eye(S.shape[-1], dtype=S.dtype, device=S.device)
        jitter = torch.zeros(S.shape[:-2], dtype=S.dtype, device=S.device)
        for jit in _JITTER:
            bad = info > 0
            jitter = torch.where(bad, torch.full_like(jitter, jit), jitter)
            info = torch.where(bad, torch.linalg.cholesky_ex(S + jitter[..., None, None] * eye).info, info)
            if not bool((info > 0).any()):
                break
        else:
            raise RuntimeError(f"posterior covariance of a candidate batch is not positive definite even with "
                               f"jitter {_JITTER[-1]:g} (shape {tuple(S.shape)})")
    return torch.linalg.cholesky(S + jitter[..., None, None] * eye)


class CachedQUCB(AcquisitionFunction):
    """``qUpperConfidenceBound(model, beta, SobolQMCNormalSampler(samples, seed))`` for a single-output exact GP
    (``SingleTaskGP``, optionally with a ``Standardize`` outcome transform) whose hyperparameters stay fixed."""

    def __init__(self, model, beta: float, q: int, samples: int = 128, seed: int | None = None,
                 autograd: bool = False):
        super().__init__(model)
        self.autograd = bool(autograd)  # True: differentiate the RBF path through autograd too (the reference)
        if q < 1 or samples < 1:
            raise ValueError(f"q and samples must be >= 1, got q={q}, samples={samples}")
        if getattr(model, "input_transform", None) is not None:
            raise TypeError("CachedQUCB evaluates the GP on raw inputs; a model with an input transform is not handled")
        self.q = int(q)
        self.beta_prime = math.sqrt(beta * math.pi / 2)
        Xt = model.train_inputs[0]
        y = model.train_targets
        self._Xt = Xt
        self._rbf = _plain_rbf(model)  # (lengthscale (1, d), constant mean) for the direct path, else None
        with torch.no_grad():
            eye = torch.eye(len(Xt), dtype=Xt.dtype, device=Xt.device)
            if self._rbf is not None:
                self._Xs = Xt / self._rbf[0]  # training inputs in lengthscale units
            L = _safe_cholesky(self._kernel(Xt, train=True) + model.likelihood.noise.reshape(-1)[0] * eye)
            self._alpha = torch.cholesky_solve((y - self._mean(Xt))[:, None], L)[:, 0]
            self._Linv_t = torch.linalg.solve_triangular(L, eye, upper=False).T.contiguous()  # L^-T
        tf = getattr(model, "outcome_transform", None)
        if tf is not None and not (hasattr(tf, "means") and hasattr(tf, "stdvs")):
            raise TypeError(f"CachedQUCB handles a Standardize outcome transform or none, got {type(tf).__name__}")
        self._y_mean = tf.means.reshape(-1)[0] if tf is not None else None
        self._y_std = tf.stdvs.reshape(-1)[0] if tf is not None else None
        # the base samples BoTorch's SobolQMCNormalSampler draws for a q-batch (shared by all t-batches)
        self._z = draw_sobol_normal_samples(d=self.q, n=samples, device=Xt.device, dtype=Xt.dtype, seed=seed)
        self._zbar = self._z.mean(0)           # f's sample mean is mu + chol(Sigma) zbar
        self._w = self._z - self._zbar         # and its deviations chol(Sigma) (z_s - zbar)

    @t_batch_mode_transform()
    def forward(self, X: torch.Tensor) -> torch.Tensor:
        """``X``: (b, q, d) candidate batches -> (b,) acquisition values."""
        if X.shape[-2] != self.q:
            raise ValueError(f"CachedQUCB was built for q={self.q}, got candidate batches of q={X.shape[-2]}")
        if self._rbf is not None and not self.autograd:
            b = X.shape[:-2]
            val = _RBFQUCB.apply(X.reshape(-1, self.q, X.shape[-1]), self)
            return val.reshape(b)
        return self._forward_autograd(X)

    def _forward_autograd(self, X: torch.Tensor) -> torch.Tensor:
        """The acquisition through autograd: the generic path, and the reference for ``_RBFQUCB``."""
        Kx = self._kernel(X, train=True)                                  # (b, q, n)
        mu = self._mean(X) + Kx @ self._alpha                             # (b, q)
        V = Kx @ self._Linv_t                                             # (b, q, n)
        S = self._kernel(X, train=False) - V @ V.transpose(-1, -2)        # (b, q, q)
        f = mu + torch.einsum("...ij,sj->s...i", _safe_cholesky(S), self._z)  # (samples, b, q)
        m = f.mean(0)
        val = (m + self.beta_prime * (f - m).abs()).amax(-1).mean(0)      # (b,)
        if self._y_std is not None:
            val = val * self._y_std + self._y_mean
        return val

    def _kernel(self, X: torch.Tensor, train: bool) -> torch.Tensor:
        """K(X, training inputs) with ``train``, else K(X, X). For a plain RBF kernel this is exp(-|x/l - z/l|^2 / 2)
        from the coordinate differences: one forward plus backward of the acquisition takes 351 aten ops this way
        against 577 through gpytorch's kernel call (its shape checks and quadratic expansion), which matters where
        the acquisition is launch-bound (a GPU)."""
        if self._rbf is None:
            return self.model.covar_module.forward(X, self._Xt if train else X)
        Xs = X / self._rbf[0]
        Zs = self._Xs if train else Xs
        return torch.exp(-0.5 * (Xs.unsqueeze(-2) - Zs.unsqueeze(-3)).pow(2).sum(-1))

    def _mean(self, X: torch.Tensor) -> torch.Tensor:
        if self._rbf is None:
            return self.model.mean_module(X)
        return self._rbf[1].expand(X.shape[:-1])


class _RBFQUCB(torch.autograd.Function):
    """``CachedQUCB``'s value for a plain RBF GP with its gradient in closed form.

    With u_s = max_q [m + beta' |f_s - m|] and i_s its maximiser, the gradient follows the chain
    val -> (m, f - m) -> (mu, chol(Sigma)) -> Sigma (Cholesky's backward) -> (K(X, Xt), K(X, X)) -> X.
    It runs about as many tensor operations as autograd's backward (75 against 84 non-view aten calls per
    forward + backward at q = 5), and the two largest, K(X, Xt) L^-T and its transpose in the backward, are
    the same; what it saves is autograd's recording and bookkeeping: 10-15 % of a call on a 2-core CPU.
    ``tests/test_cached_qucb.py`` checks it against autograd and against BoTorch."""

    @staticmethod
    def forward(ctx, X: torch.Tensor, acq: "CachedQUCB") -> torch.Tensor:
        Kx = acq._kernel(X, train=True)                                    # (b, q, n)
        mu = acq._mean(X) + Kx @ acq._alpha                                # (b, q)
        V = Kx @ acq._Linv_t                                               # (b, q, n)
        Kq = acq._kernel(X, train=False)                                   # (b, q, q)
        Lc = _safe_cholesky(Kq - V @ V.transpose(-1, -2))                  # (b, q, q)
        dev = torch.einsum("bij,sj->sbi", Lc, acq._w)                      # f_s - m  (samples, b, q)
        m = mu + Lc @ acq._zbar                                            # (b, q)
        u, arg = (m + acq.beta_prime * dev.abs()).max(-1)                  # (samples, b)
        val = u.mean(0)
        ctx.acq = acq
        ctx.save_for_backward(X / acq._rbf[0], Kx, V, Kq, Lc, dev, arg)  # X in lengthscale units, as _kernel
        if acq._y_std is not None:
            val = val * acq._y_std + acq._y_mean
        return val

    @staticmethod
    def backward(ctx, g_val: torch.Tensor):
        acq = ctx.acq
        Xs, Kx, V, Kq, Lc, dev, arg = ctx.saved_tensors
        n_s, q = dev.shape[0], dev.shape[-1]
        g = g_val / n_s if acq._y_std is None else g_val * (acq._y_std / n_s)      # (b,)
        # the maximiser as a 0/1 mask (one_hot would check its input's range: a host sync on a GPU)
        pick = (arg[..., None] == torch.arange(q, device=arg.device)).to(dev.dtype)  # (samples, b, q)
        g_m = g[:, None] * pick.sum(0)                                             # d val / d m   (b, q)
        g_dev = (acq.beta_prime * g)[None, :, None] * pick * dev.sign()            # d val / d dev (samples, b, q)
        g_L = (g_m[:, :, None] * acq._zbar + torch.einsum("sbi,sj->bij", g_dev, acq._w)).tril()
        # Cholesky's backward: dS = L^-T Phi(L^T dL) L^-1, symmetrised (Phi: lower triangle, diagonal halved)
        P = Lc.transpose(-1, -2) @ g_L
        P = P.tril() - 0.5 * torch.diag_embed(P.diagonal(dim1=-2, dim2=-1))
        gS = torch.linalg.solve_triangular(Lc.transpose(-1, -2), P, upper=True)
        gS = torch.linalg.solve_triangular(Lc, gS, upper=False, left=False)
        gS = 0.5 * (gS + gS.transpose(-1, -2))                                     # (b, q, q)
        # S = K(X, X) - V V^T with V = K(X, Xt) L^-T;  mu = c + K(X, Xt) alpha
        g_Kx = (-2.0 * gS @ V) @ acq._Linv_t.transpose(-1, -2) + g_m[:, :, None] * acq._alpha   # (b, q, n)
        A = g_Kx * Kx                                  # d/dXs_i of exp(-|Xs_i - Z_j|^2 / 2) = -k_ij (Xs_i - Z_j)
        B = gS * Kq
        g_Xs = -(A.sum(-1, keepdim=True) * Xs - A @ acq._Xs) - 2.0 * (B.sum(-1, keepdim=True) * Xs - B @ Xs)
        return g_Xs / acq._rbf[0], None


def _plain_rbf(model):
    """(lengthscale (1, d), constant) of a GP with gpytorch's ``RBFKernel`` (one lengthscale per input, no
    batch shape, no output scale) and ``ConstantMean``, detached; None for any other model (the generic path)."""
    from gpytorch.kernels import RBFKernel
    from gpytorch.means import ConstantMean

    cov, mean = model.covar_module, model.mean_module
    if type(cov) is not RBFKernel or type(mean) is not ConstantMean or cov.active_dims is not None:
        return None
    ls = cov.lengthscale.detach()
    if ls.dim() != 2 or ls.shape[0] != 1 or mean.constant.numel() != 1:
        return None
    return ls, mean.constant.detach().reshape(())
