"""A batch of poses by greedy UCB over a candidate set: the acquisition of the official code's optimiser (UCB
maximised by ranking sampled candidates, a batch built one point at a time with a believer for the pending
points), on the search's GP.

For a fitted exact GP with a plain RBF kernel (``SingleTaskGP``'s default: no output scale, so k(x, x) = 1 on
the standardised outcome) and fixed hyperparameters:

    mu(c)      = m + K(c, Xt) alpha                        V(c) = L^-1 K(Xt, c)   (L L^T = K + noise I)
    s2_0(c)    = 1 - |V(c)|^2
    ucb_j(c)   = mu(c) + kappa * sqrt(s2_j(c))             pick x_j = argmax_c ucb_j over the candidates
    s2_j(c)    = s2_{j-1}(c) - cov_{j-1}(c, x_j)^2 / (s2_{j-1}(x_j) + noise)

i.e. the GP conditioned on the pending points at its own mean (the kriging believer: the mean stays, the
variance near a pending point drops), so the batch spreads out where the mean alone would stack it. All
candidates' V(c) come from one matrix product, and each pick after the first is a matrix-vector product:
no gradient steps, no per-call overhead. The candidates are a fresh uniform sample of the box plus Gaussian
perturbations of the best observations at a few fractions of the GP's lengthscales, so the ranking resolves
peaks narrower than the global sample's spacing (``docs/design/search.md``).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from mobipi_pipeline.search.cached_qucb import _plain_rbf, _safe_cholesky

GLOBAL_CANDIDATES = 512            # uniform over the box, fresh each iteration
LOCAL_STARTS = 8                   # best distinct observations the local candidates perturb
LOCAL_SCALES = (0.05, 0.2, 0.6)    # perturbation sd as fractions of the GP's lengthscale per dimension
LOCAL_PER_SCALE = 32               # candidates per start and scale
SHORTLIST = 64                     # candidates the greedy picks are made among (``GreedyUCB.propose``)
TOP_SCAN = 512                     # the local starts are looked for among this many best observations


_LOG_TINY = math.log(1e-300)  # ``GreedyUCB._k``: exponents at or below it give exactly 0, as ``flush_tiny``


def flush_tiny(K: torch.Tensor) -> torch.Tensor:
    """``K`` with entries below 1e-300 set to 0, in place: a guard. Kernel values of points some 37 lengthscales
    apart underflow into subnormal floats, on which x86 arithmetic is far slower. A term below 1e-300 cannot
    change a product's sum of ordinary-sized terms. (In the searches measured so far no value fell that low, so
    it changed neither their results nor their time.)"""
    return K.masked_fill_(K < 1e-300, 0.0)


class GreedyUCB:
    """The GP posterior on the conditioning set, kept across BO iterations, and the greedy batch over candidates.

    ``condition(X, Y, hyper)`` takes the conditioning inputs (n, d), raw outcomes (n,) and the fitted
    hyperparameters (``GPHyper``); while the hyperparameters stay and ``X`` only grows by rows appended at the
    end (the search's BO observations), the Cholesky factor and its inverse are extended by those rows
    (O(n^2) per row) instead of refactorised (O(n^3)). ``propose(C, q)``: indices of ``q`` candidates."""

    def __init__(self, kappa: float):
        self.kappa = float(kappa)
        self._hyper = None
        self._X = None          # conditioning inputs in lengthscale units (n, d)
        self._L = None          # chol(K + noise I)      (views of ``_buf``: ``_set``)
        self._Linv_t = None     # L^-T
        self._Linv_t32 = None   # L^-T in float32
        self._buf = None

    def condition(self, X: torch.Tensor, Y: torch.Tensor, hyper: "GPHyper") -> None:
        Xs = X / hyper.lengthscale
        n0 = 0 if self._X is None else len(self._X)
        if hyper is not self._hyper or n0 > len(Xs) or not torch.equal(self._X, Xs[:n0]):
            n0 = 0
        with torch.no_grad():
            if n0 == 0:
                eye = torch.eye(len(Xs), dtype=Xs.dtype, device=Xs.device)
                L = _safe_cholesky(self._k(Xs, Xs) + hyper.noise * eye)
                self._allocate(len(Xs), Xs)
                self._set(0, L, torch.linalg.solve_triangular(L, eye, upper=False).T)
            elif n0 < len(Xs):
                self._extend(Xs, n0, hyper.noise)
        self._X, self._hyper = Xs, hyper
        # BoTorch's Standardize: mean and unbiased sd of the outcomes (sd 1 where they are all equal)
        sd = Y.std() if len(Y) > 1 else torch.ones((), dtype=Y.dtype, device=Y.device)
        sd = torch.where(sd >= 1e-8, sd, torch.ones_like(sd))
        r = (Y - Y.mean()) / sd - hyper.mean
        self._alpha = self._Linv_t @ (self._Linv_t.T @ r)

    def _allocate(self, n: int, like: torch.Tensor) -> None:
        """Zeroed buffers for L, L^-T (float64) and L^-T in float32 with room for ``n`` rows and a margin, so that
        a BO iteration's rows are written into them rather than into new n x n matrices (``_set``)."""
        cap = n + max(64, n // 2)
        self._buf = [torch.zeros((cap, cap), dtype=dt, device=like.device)
                     for dt in (like.dtype, like.dtype, torch.float32)]

    def _set(self, n0: int, L_new: torch.Tensor, Lit_new: torch.Tensor) -> None:
        """Write rows n0.. of L (``L_new``: (m, n)) and columns n0.. of L^-T (``Lit_new``: (n, m)); the rows and
        columns before n0 stay. ``self._L`` / ``self._Linv_t`` / ``self._Linv_t32`` are views of the n x n
        corner."""
        n = L_new.shape[1]
        if n > self._buf[0].shape[0]:  # no room left: copy the corner into larger buffers
            old = [b[:n0, :n0] for b in self._buf]
            self._allocate(n, L_new)
            for b, o in zip(self._buf, old):
                b[:n0, :n0] = o
        Lb, Litb, Lit32b = self._buf
        Lb[n0:n, :n] = L_new
        Litb[:n, n0:n] = Lit_new
        Lit32b[:n, n0:n] = Lit_new
        self._L, self._Linv_t, self._Linv_t32 = Lb[:n, :n], Litb[:n, :n], Lit32b[:n, :n]

    def _extend(self, Xs: torch.Tensor, n0: int, noise: torch.Tensor) -> None:
        """Append rows n0.. of ``Xs`` to the factor: L = [[L0, 0], [B, Lc]] with B = K10 L0^-T and
        Lc = chol(K11 + noise I - B B^T); L^-1 = [[L0^-1, 0], [-Lc^-1 B L0^-1, Lc^-1]]."""
        old, new = Xs[:n0], Xs[n0:]
        B = self._k(new, old) @ self._Linv_t                              # (m, n0)
        eye = torch.eye(len(new), dtype=Xs.dtype, device=Xs.device)
        Lc = _safe_cholesky(self._k(new, new) + noise * eye - B @ B.T)
        Lc_inv = torch.linalg.solve_triangular(Lc, eye, upper=False)
        self._set(n0, torch.cat([B, Lc], 1), torch.cat([-(Lc_inv @ B @ self._Linv_t.T).T, Lc_inv.T], 0))

    @staticmethod
    def _k(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
        """exp(-|a - b|^2 / 2) for inputs already in lengthscale units, 0 below 1e-300 (``flush_tiny``), in four
        passes over the (a, b) matrix: the exponent a.b - |a|^2/2 - |b|^2/2 by one ``addmm``, then in place its
        clamp at 0 (a distance is not negative), -inf where it is below log(1e-300), and exp."""
        E = ((A * A).sum(-1).mul_(-0.5)[:, None] + (B * B).sum(-1).mul_(-0.5)[None, :]).addmm_(A, B.T)
        return torch.nn.functional.threshold_(E.clamp_(max=0.0), _LOG_TINY, -math.inf).exp_()

    @torch.no_grad()
    def propose(self, C: torch.Tensor, q: int) -> list[int]:
        """``C``: (c, d) candidates (normalised inputs) -> the indices of the ``q`` picks, in order.

        The mean is computed in float64 (alpha's terms cancel), the variance's product V = K(c, Xt) L^-T, the one
        (c x n x n) product, in float32: its largest error in s2 was 1.7e-6 at n = 756 and c = 1,280, against the
        noise floor of 1e-4 (standardised units). The greedy picks are then made
        among the ``SHORTLIST`` best candidates by the first UCB: the variance only drops as picks are added,
        so a candidate outside them cannot beat the shortlist's pick while that pick's UCB is at least the best
        outside value; where it is not, the pick is made over all candidates (the same batch either way)."""
        h = self._hyper
        Cs = C / h.lengthscale
        c2 = (Cs * Cs).sum(-1)
        Kc = self._k(Cs, self._X)                          # (c, n)
        mu = h.mean + Kc @ self._alpha                     # (c,)
        V = Kc.to(torch.float32) @ self._Linv_t32          # (c, n)
        s2 = (1.0 - (V * V).sum(-1)).clamp_min(0.0).to(mu.dtype)
        ucb0 = mu + self.kappa * s2.sqrt()
        m = min(SHORTLIST, len(C))
        top = torch.topk(ucb0, m).indices if m < len(C) else torch.arange(len(C), device=C.device)
        bar = float(ucb0[torch.topk(ucb0, m + 1).indices[-1]]) if m < len(C) else -math.inf
        picks = self._greedy(top, mu, s2, V, Cs, c2, q, bar)
        if picks is None:  # a shortlist pick fell below the best candidate outside it: all candidates
            picks = self._greedy(torch.arange(len(C), device=C.device), mu, s2, V, Cs, c2, q, -math.inf)
        return picks

    def _greedy(self, idx, mu, s2, V, Cs, c2, q, bar):
        """Greedy UCB with the kriging believer over candidates ``idx``; None if a pick's UCB drops below ``bar``."""
        mu, s2, V, Cs, c2 = mu[idx], s2[idx], V[idx].to(mu.dtype), Cs[idx], c2[idx]
        noise = self._hyper.noise
        picks: list[int] = []
        U: list[torch.Tensor] = []                         # u_k = cov_{k-1}(., x_k) / sqrt(s2_{k-1}(x_k) + noise)
        for _ in range(int(q)):
            ucb = mu + self.kappa * s2.sqrt()
            if picks:
                ucb[picks] = -torch.inf                    # a pending pose is not proposed twice
            j = int(torch.argmax(ucb))
            if float(ucb[j]) < bar:
                return None
            picks.append(j)
            kj = flush_tiny(torch.exp(-0.5 * (c2 + c2[j] - 2.0 * Cs @ Cs[j]).clamp_min(0.0)))
            cov = kj - V @ V[j]                            # the covariance with x_j given the data
            for u in U:
                cov = cov - u * u[j]
            u = cov / torch.sqrt(s2[j] + noise)
            U.append(u)
            s2 = (s2 - u * u).clamp_min(0.0)
        return [int(idx[j]) for j in picks]


class GPHyper:
    """A fitted GP's hyperparameters, detached: lengthscale (d,), constant mean and noise (standardised units).
    One object per fit: ``GreedyUCB`` refactorises when it is handed a new one."""

    def __init__(self, gp):
        rbf = _plain_rbf(gp)
        if rbf is None:
            raise TypeError("greedy_ucb needs a GP with a plain RBF kernel and a constant mean (SingleTaskGP's default)")
        if getattr(gp, "input_transform", None) is not None:
            raise TypeError("greedy_ucb evaluates the GP on raw inputs; a model with an input transform is not handled")
        self.lengthscale = rbf[0].reshape(-1).clone()
        self.mean = rbf[1].clone()
        self.noise = gp.likelihood.noise.detach().reshape(-1)[0].clone()


def candidates(rng: np.random.Generator, X: np.ndarray, S: np.ndarray, lengthscale: np.ndarray,
               n_global: int = GLOBAL_CANDIDATES, starts: int = LOCAL_STARTS, scales=LOCAL_SCALES,
               per_scale: int = LOCAL_PER_SCALE) -> np.ndarray:
    """(c, d) candidates in [0, 1]^d: ``n_global`` uniform, then ``per_scale`` Gaussian perturbations at each of
    ``scales`` (x the lengthscale) of each of the ``starts`` best observations ``X`` (scores ``S``) that lie at
    least a lengthscale apart (the best of each mode, not its neighbours)."""
    d = X.shape[1]
    parts = [rng.uniform(0.0, 1.0, size=(n_global, d))]
    ls = np.asarray(lengthscale, float).reshape(-1)
    order = np.argsort(-S, kind="stable")[:TOP_SCAN]
    Z = X[order] / ls
    # in score order, each observation a lengthscale away from every one chosen before it
    free = np.ones(len(order), bool)  # not within a lengthscale of a chosen one
    chosen: list[int] = []
    while len(chosen) < starts and free.any():
        r = int(np.argmax(free))
        chosen.append(r)
        free &= ((Z - Z[r]) ** 2).sum(-1) >= 1.0
    for r in chosen:
        for s in scales:
            parts.append(np.clip(X[order[r]] + rng.normal(0.0, 1.0, size=(per_scale, d)) * (s * ls), 0.0, 1.0))
    return np.concatenate(parts)
