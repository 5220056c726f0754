"""Spatial mobilization feasibility: success S(sigma) under N(0, sigma^2) noise on the training pose's
(x, y, yaw), the fit S = C0 exp(-gamma sigma) and phi = ln 2 / gamma.

The fit maximises the binomial likelihood of the observed success counts (C0 in (0, 1], gamma >= 0) instead of
regressing log S: a zero-success point then counts as what it is, k = 0 of n trials -- evidence that S is
small there, weighted by its n -- rather than log 0 = -inf dominating (or being dropped from) a log-linear fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mobipi_pipeline.errors import InputError


@dataclass(frozen=True)
class FeasibilityFit:
    c0: float
    gamma: float

    @property
    def phi(self) -> float:
        return math.log(2) / self.gamma if self.gamma > 0 else math.inf

    def predict(self, sigma) -> np.ndarray:
        return self.c0 * np.exp(-self.gamma * np.asarray(sigma, float))

    def to_dict(self) -> dict:
        """JSON-safe: ``gamma`` and ``phi`` are None when no episode succeeded (no finite fit)."""
        fin = math.isfinite(self.gamma)
        return {"c0": self.c0, "gamma": self.gamma if fin else None, "phi": self.phi if fin else None}


def perturbed_poses(pose, sigma: float, n: int, seed: int) -> np.ndarray:
    """``n`` poses around ``pose`` with N(0, sigma^2) added to x, y (m) and yaw (rad); seeded."""
    rng = np.random.default_rng([int(seed), int(round(sigma * 1e4))])
    return np.asarray(pose, float)[None] + rng.normal(0.0, sigma, size=(n, 3)) * (sigma > 0)


def fit_feasibility(sigmas, successes, trials) -> FeasibilityFit:
    """Binomial maximum-likelihood fit of S(sigma) = C0 exp(-gamma sigma) (counts may be fractional)."""
    from scipy.optimize import minimize

    s = np.asarray(sigmas, float)
    k = np.asarray(successes, float)
    n = np.asarray(trials, float)
    if not (s.shape == k.shape == n.shape) or s.ndim != 1 or len(s) < 2:
        raise InputError("feasibility fit needs matching 1-D sigmas, successes and trials (at least 2 points)")
    if (n <= 0).any() or (k < 0).any() or (k > n).any():
        raise InputError("feasibility fit: trials must be > 0 and 0 <= successes <= trials")
    if k.sum() == 0:
        return FeasibilityFit(0.0, math.inf)
    eps = 1e-9

    def nll(theta):
        c0 = 1.0 / (1.0 + math.exp(-theta[0]))
        gamma = math.exp(theta[1])
        p = np.clip(c0 * np.exp(-gamma * s), eps, 1 - eps)
        return -float((k * np.log(p) + (n - k) * np.log(1 - p)).sum())

    rate0 = max(k[np.argmin(s)] / n[np.argmin(s)], 0.05)
    starts = [(math.log(min(rate0, 0.95) / (1 - min(rate0, 0.95))), math.log(g)) for g in (1.0, 5.0, 20.0, 80.0)]
    best = min((minimize(nll, x0, method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-10, "maxiter": 4000})
                for x0 in starts), key=lambda r: r.fun)
    return FeasibilityFit(1.0 / (1.0 + math.exp(-best.x[0])), math.exp(best.x[1]))


def binomial_interval(k, n, z: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval (z = 1: about +-1 standard error), as (low, high)."""
    k, n = np.asarray(k, float), np.asarray(n, float)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    # at k = 0 or k = n one end is p itself, which c -/+ h misses by a rounding error: keep p inside, and
    # both ends in [0, 1] (0/20 printed its low end as -0.00)
    return np.clip(np.minimum(c - h, p), 0.0, 1.0), np.clip(np.maximum(c + h, p), 0.0, 1.0)


def feasibility_plot(sigmas, successes, trials, fit: FeasibilityFit | None, title: str = "") -> bytes:
    """PNG: success rate per sigma with binomial error bars, and the fitted curve (none when ``fit`` is None)."""
    from mobipi_pipeline.plotting import figure_png, pyplot

    plt = pyplot()

    s, k, n = (np.asarray(v, float) for v in (sigmas, successes, trials))
    lo, hi = binomial_interval(k, n)
    p = k / n
    fig, ax = plt.subplots(figsize=(5, 3.4), dpi=110)
    ax.errorbar(s, p, yerr=np.vstack([p - lo, hi - p]), fmt="o", capsize=3, label="success (Wilson ±1 s.e.)")
    xs = np.linspace(0, max(s.max(), 0.3), 200)
    if fit is not None and math.isfinite(fit.gamma):
        ax.plot(xs, fit.predict(xs), "-", label=f"C0 e^(-γσ): C0={fit.c0:.2f}, γ={fit.gamma:.3g}, φ={fit.phi:.3g}")
    ax.set_xlabel("σ of base-pose noise (m, rad)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(title or "spatial feasibility")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return figure_png(fig)
