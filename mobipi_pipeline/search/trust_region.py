"""Local refinement by a trust region with its own GP (after TuRBO, Eriksson et al. 2019), an alternative to the
compass search of ``bayes_opt``.

K's peak at the training-relative pose is a few centimetres wide, narrower than the search's global GP resolves:
its lengthscales are fitted over the whole room. Here each round fits a fresh GP on the observations near the
incumbent only, in the trust region's own coordinates, so its lengthscales are those of the peak, and picks the
round's poses by greedy UCB (``greedy_ucb.GreedyUCB``) over candidates inside the region. The region is a box of
half-width ``length`` x the compass's first step around the incumbent; it doubles after ``SUCCESS_TOLERANCE``
rounds in a row that improved and halves after ``FAILURE_TOLERANCE`` rounds in a row that did not.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch

LENGTH_INIT = 1.0        # half-width at the start, in compass first steps (6 cm / 6 cm / 6 deg)
LENGTH_MIN = 1.0 / 16
LENGTH_MAX = 2.0
SUCCESS_TOLERANCE = 2
FAILURE_TOLERANCE = 2
LOCAL_POINTS = 256       # the local GP's observations at most: the nearest to the incumbent
CANDIDATES = 768         # per round: uniform in the region, half again as Gaussian draws around the incumbent
MIN_GAIN = 1e-4          # an improvement smaller than this counts as none


class TrustRegion:
    """One trust region from ``x`` (normalised, score ``s``); ``observations() -> (X, S)`` gives every observation
    so far (normalised poses, scores). ``propose(batch)`` gives a round's poses, ``tell(scores)`` takes their
    scores: the interface of ``bayes_opt._Compass``."""

    def __init__(self, x: np.ndarray, s: float, step: np.ndarray, rng, observations, kappa: float = 1.96,
                 device: torch.device | None = None):
        self.observations = observations
        self.best_x, self.best_s = np.asarray(x, float).copy(), float(s)
        self.step, self.rng, self.kappa = np.asarray(step, float), rng, float(kappa)
        self.length = LENGTH_INIT
        self.successes = self.failures = 0
        self.device = device or torch.device("cpu")
        self._round: np.ndarray | None = None

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        half = self.length * self.step
        return np.clip(self.best_x - half, 0.0, 1.0), np.clip(self.best_x + half, 0.0, 1.0)

    def propose(self, batch: int) -> np.ndarray:
        from botorch.exceptions.errors import ModelFittingError
        from botorch.exceptions.warnings import InputDataWarning
        from botorch.models import SingleTaskGP
        from botorch.models.transforms import Standardize
        from gpytorch.mlls import ExactMarginalLogLikelihood

        from mobipi_pipeline.search.greedy_ucb import GPHyper, GreedyUCB
        from mobipi_pipeline.search.rbf_mll import fit_mll

        X, S = self.observations()
        lo, hi = self._box()
        width = np.maximum(hi - lo, 1e-12)
        # the local data: the nearest observations in the region's units (twice its half-width counts as near)
        dist = np.abs((X - self.best_x) / (self.length * self.step)).max(1)
        near = np.flatnonzero(dist <= 2.0)
        near = near[np.argsort(dist[near], kind="stable")[:LOCAL_POINTS]]
        m = len(near)
        C = np.concatenate([self.rng.uniform(lo, hi, size=(CANDIDATES, len(lo))),
                            np.clip(self.best_x + self.rng.normal(0.0, 0.25, size=(CANDIDATES // 2, len(lo)))
                                    * (hi - lo), lo, hi)])
        if m < 2 * len(lo) + 2:  # too few to fit: uniform in the region
            pick = self.rng.choice(len(C), batch, replace=False)
            self._round = C[pick]
            return self._round

        def to_unit(A):  # the GP's inputs: the region's box as [0, 1]^d
            return (A - lo) / width

        Xt = torch.tensor(to_unit(X[near]), dtype=torch.float64, device=self.device)
        Yt = torch.tensor(S[near], dtype=torch.float64, device=self.device)[:, None]
        with warnings.catch_warnings():
            # the near observations reach past the region's box, so the inputs span about [-0.5, 1.5]^d, not the
            # unit cube BoTorch checks for; and equal scores (all zero, say) are a normal state of a search
            warnings.filterwarnings("ignore", category=InputDataWarning)
            gp = SingleTaskGP(Xt, Yt, outcome_transform=Standardize(m=1))
            try:
                fit_mll(ExactMarginalLogLikelihood(gp.likelihood, gp))
            except ModelFittingError:  # (a degenerate local set: the priors' values stay)
                pass
        greedy = GreedyUCB(self.kappa)
        greedy.condition(Xt, Yt[:, 0], GPHyper(gp))
        idx = greedy.propose(torch.tensor(to_unit(C), dtype=torch.float64, device=self.device), batch)
        self._round = C[idx]
        return self._round

    def tell(self, sc: np.ndarray) -> None:
        j = int(np.argmax(sc))
        if sc[j] > self.best_s + MIN_GAIN:
            self.best_x, self.best_s = self._round[j].copy(), float(sc[j])
            self.successes, self.failures = self.successes + 1, 0
        else:
            self.successes, self.failures = 0, self.failures + 1
        if self.successes >= SUCCESS_TOLERANCE:
            self.length, self.successes = min(2.0 * self.length, LENGTH_MAX), 0
        elif self.failures >= FAILURE_TOLERANCE:
            self.length, self.failures = max(0.5 * self.length, LENGTH_MIN), 0
