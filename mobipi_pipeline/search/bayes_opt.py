"""Bayesian optimisation of the base pose: uniform initial poses, then iterations of batch qUCB (kappa = 1.96)
on a float64 GP over inputs normalised to [0, 1]^d. Bounds: the floor rectangle in x, y and yaw = start
heading +- pi/2 (optionally a 4th dimension, e.g. camera height). Returns the best observed pose and the full
history (poses, scores, codes), with the seconds spent scoring, fitting the GP and optimising the acquisition
in ``extra``. Same seed -> same result.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import torch

from mobipi_pipeline.search.acquisitions import ACQUISITIONS, REFINEMENTS


@dataclass
class SearchResult:
    best_pose: np.ndarray
    best_score: float
    poses: np.ndarray        # (E, d) every evaluated pose, in order
    scores: np.ndarray       # (E,)
    codes: np.ndarray        # (E,)
    iteration: np.ndarray    # (E,) 0 = initial design, i = BO iteration
    seconds: float
    method: str
    extra: dict = field(default_factory=dict)

    def best_so_far(self) -> np.ndarray:
        return np.maximum.accumulate(self.scores)


def pose_bounds(floor_rect, start_yaw: float, extra_dims: list[tuple[float, float]] | None = None) -> np.ndarray:
    x0, y0, x1, y1 = floor_rect
    b = [(x0, x1), (y0, y1), (start_yaw - math.pi / 2, start_yaw + math.pi / 2)] + list(extra_dims or [])
    return np.asarray(b, dtype=float)


REFINE_STARTS = 3  # distinct modes the refinement starts from (``_refine``)
REFINE_STEP = (0.06, 0.06, math.radians(6.0))  # the compass's first step (m, m, rad); extra dimensions: 3 % of the range


def _excluded(poses: np.ndarray, exclusions, radius: float) -> np.ndarray:
    if not exclusions:
        return np.zeros(len(poses), bool)
    ex = np.asarray(exclusions, dtype=float).reshape(-1, 2)
    d = np.linalg.norm(poses[:, None, :2] - ex[None], axis=-1)
    return (d < radius).any(1)


def _quiet_constant_scores(fn):
    """Silence BoTorch's InputDataWarning for outcomes of zero variance: K = 0 at every pose so far is a normal
    state of a search (the GP then stays flat and the acquisition explores), not a scaling mistake."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from botorch.exceptions.warnings import InputDataWarning

        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"Data \(outcome observations\) is not standardized \(std = "
                                    r"tensor\(\[0\.\]", category=InputDataWarning)
            return fn(*args, **kwargs)
    return wrapper


@_quiet_constant_scores
def bayes_opt_search(score_fn, bounds: np.ndarray, n_init: int, iterations: int, batch: int, seed: int,
                     kappa: float = 1.96, exclusions=None, exclusion_radius: float = 0.5,
                     progress=None, refit_every: int = 5, gp_device: str | None = None,
                     refine: int = 0, feasible=None, fit_points: int = 512,
                     condition_points: int | None = 256, refit_growth: float = 0.1,
                     acq_maxiter: int | None = None, refine_starts: int = REFINE_STARTS,
                     acquisition: str = "qucb", refine_method: str = "compass") -> SearchResult:
    """``score_fn(poses (n, d)) -> ScoreResult``; ``exclusions``: earlier picks (x, y) to stay away from.

    ``n_init`` initial poses (uniform in the box, or from the poses ``feasible(poses) -> bool mask`` accepts),
    then ``iterations`` rounds of qUCB (``kappa``, ``batch`` poses a round, BoTorch's 128-sample estimate from
    ``CachedQUCB``), then ``refine`` rounds of local refinement (``_refine``; 0 = the paper's method).
    The GP's hyperparameters are fitted at the first iteration and every ``refit_every`` iterations once the
    observations grew by ``refit_growth``, warm-started, on at most ``fit_points`` observations (the best
    eighth and a seeded random rest); in between the GP is conditioned with the last fitted values on every BO
    observation plus ``condition_points`` of the initial design (None = all), chosen once the same way.
    ``acq_maxiter`` caps L-BFGS-B's iterations per acquisition (None = BoTorch's 2,000). ``gp_device``: where
    the GP and the acquisition run (default CUDA when present). ``refine_starts``: the refinement's compasses
    start from this many distinct modes. ``acquisition``: ``"qucb"`` (BoTorch's MC batch UCB optimised by
    L-BFGS-B) or ``"greedy_ucb"`` (UCB ranked over sampled candidates, the batch built greedily with the kriging
    believer: ``search/greedy_ucb.py``; ``acq_maxiter`` does not apply). ``refine_method``: ``"compass"``
    (``_Compass``) or ``"trust_region"`` (``search/trust_region.py``). Why each of these:
    ``docs/design/search.md``.
    """
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Standardize
    from botorch.optim import optimize_acqf
    from gpytorch.mlls import ExactMarginalLogLikelihood

    from mobipi_pipeline.search.cached_qucb import CachedQUCB
    from mobipi_pipeline.search.greedy_ucb import GPHyper, GreedyUCB, candidates
    from mobipi_pipeline.search.rbf_mll import fit_mll

    if acquisition not in ACQUISITIONS:
        raise ValueError(f"acquisition must be one of {', '.join(ACQUISITIONS)}, got {acquisition!r}")
    if refine_method not in REFINEMENTS:
        raise ValueError(f"refine_method must be one of {', '.join(REFINEMENTS)}, got {refine_method!r}")
    if refit_every < 1:
        raise ValueError(f"refit_every must be >= 1, got {refit_every}")
    if acq_maxiter is not None and acq_maxiter < 1:
        raise ValueError(f"acq_maxiter must be >= 1 or None, got {acq_maxiter}")
    acq_options = {} if acq_maxiter is None else {"maxiter": int(acq_maxiter)}
    t0 = time.perf_counter()
    dev = torch.device(gp_device or ("cuda" if torch.cuda.is_available() else "cpu"))
    rng = np.random.default_rng([int(seed), 0xB0])
    fit_rng = np.random.default_rng([int(seed), 0xF17])
    cand_rng = np.random.default_rng([int(seed), 0xCA4D])  # greedy_ucb's candidates
    greedy = GreedyUCB(kappa) if acquisition == "greedy_ucb" else None
    torch.manual_seed(int(seed))
    lo, hi = bounds[:, 0], bounds[:, 1]
    d = len(bounds)
    hist = ([], [], [], [])  # normalised poses, scores, codes, iteration index: one array per scored batch
    spent = {"score": 0.0, "fit": 0.0, "acquisition": 0.0}  # seconds by part, in SearchResult.extra
    t = time.perf_counter()
    _score_batch(score_fn, lo, hi, _initial_design(rng, n_init, d, lo, hi, feasible), 0, hist, exclusions,
                 exclusion_radius)
    spent["score"] += time.perf_counter() - t
    xs, ys = hist[0], hist[1]
    keep = _fit_subset(ys[0], condition_points, np.random.default_rng([int(seed), 0xC0D])) \
        if condition_points is not None else np.arange(len(ys[0]))
    hyper = None  # the last fitted hyperparameters (state dict without the training data)
    n_fit = 0     # observations when they were fitted
    for it in range(1, iterations + 1):
        X_obs, Y_obs = np.concatenate(xs), np.concatenate(ys)  # every observation so far
        X_all, Y_all = X_obs, Y_obs                               # the GP's conditioning set
        n_obs = len(Y_all)
        if len(keep) < len(ys[0]):  # the initial design's subset, then every BO observation
            idx = np.concatenate([keep, np.arange(len(ys[0]), n_obs)])
            X_all, Y_all = X_all[idx], Y_all[idx]
        Xt = torch.tensor(X_all, dtype=torch.float64, device=dev)
        Yt = torch.tensor(Y_all, dtype=torch.float64, device=dev)[:, None]
        t = time.perf_counter()
        if hyper is None or ((it - 1) % refit_every == 0 and n_obs >= (1.0 + refit_growth) * n_fit):
            n_fit = n_obs
            sub = _fit_subset(Y_all, fit_points, fit_rng)
            fit_gp = SingleTaskGP(Xt[sub], Yt[sub], outcome_transform=Standardize(m=1))
            if hyper is not None:
                fit_gp.load_state_dict(hyper, strict=False)
            fit_mll(ExactMarginalLogLikelihood(fit_gp.likelihood, fit_gp))
            hyper = {k: v.detach().clone() for k, v in fit_gp.state_dict().items()
                     if not k.startswith("outcome_transform")}
            if greedy is not None:
                fitted = GPHyper(fit_gp)
        spent["fit"] += time.perf_counter() - t
        t = time.perf_counter()
        if greedy is not None:
            greedy.condition(Xt, Yt[:, 0], fitted)
            C = candidates(cand_rng, X_obs, Y_obs, fitted.lengthscale.cpu().numpy())
            cand = C[greedy.propose(torch.tensor(C, dtype=torch.float64, device=dev), batch)]
        else:
            gp = SingleTaskGP(Xt, Yt, outcome_transform=Standardize(m=1))
            gp.load_state_dict(hyper, strict=False)
            gp.eval()
            # BoTorch's qUCB with a 128-sample Sobol sampler, evaluated from a cache of the GP's training side
            acq = CachedQUCB(gp, beta=kappa**2, q=batch, samples=128, seed=int(seed) + it)
            cand, _ = optimize_acqf(acq, bounds=torch.tensor([[0.0] * d, [1.0] * d], dtype=torch.float64, device=dev),
                                    q=batch, num_restarts=4, raw_samples=256,
                                    options=acq_options | {"seed": int(seed) + it})
            cand = cand.detach().cpu().numpy().clip(0, 1)
        spent["acquisition"] += time.perf_counter() - t
        t = time.perf_counter()
        _score_batch(score_fn, lo, hi, cand, it, hist, exclusions, exclusion_radius)
        spent["score"] += time.perf_counter() - t
        if progress:
            progress(it, float(np.concatenate(ys).max()))
    if refine:
        t = time.perf_counter()
        _refine(score_fn, lo, hi, hist, refine, batch, rng, iterations, exclusions, exclusion_radius,
                starts=refine_starts, method=refine_method, kappa=kappa, device=dev)
        spent["score"] += time.perf_counter() - t
    X_all, S, C, I = (np.concatenate(h) for h in hist)
    P_all = lo + X_all * (hi - lo)
    best = best_index(S, C)
    return SearchResult(best_pose=P_all[best], best_score=float(S[best]), poses=P_all, scores=S, codes=C,
                        iteration=I, seconds=time.perf_counter() - t0,
                        method=f"bo_{acquisition}" + ({"compass": "+refine", "trust_region": "+trust_region"}[
                            refine_method] if refine else ""),
                        extra={f"seconds_{k}": round(v, 3) for k, v in spent.items()})


# ties in K (all zeros, say, where no pose sees the target) go to the pose that failed the least: passed every
# check, then target not visible, then outside the cone, then in collision
_CODE_RANK = {-2: 0, -3: 1, -1: 2}


def best_index(scores: np.ndarray, codes: np.ndarray) -> int:
    """The index of the best score; among equal scores the first whose rejection code is the mildest."""
    scores, codes = np.asarray(scores, float), np.asarray(codes, float)
    rank = np.array([_CODE_RANK.get(int(c), 3) if c < 0 else 3 for c in codes])
    top = np.flatnonzero(scores == scores.max())
    return int(top[np.argmax(rank[top])])


def _fit_subset(y: np.ndarray, m: int, rng) -> np.ndarray:
    """Indices of at most ``m`` observations for the hyperparameter fit: the best ``m // 8`` and a random rest."""
    n = len(y)
    if n <= m:
        return np.arange(n)
    order = np.argsort(-y, kind="stable")
    top, rest = order[: m // 8], order[m // 8:]
    return np.sort(np.concatenate([top, rng.choice(rest, m - len(top), replace=False)]))


def _score_batch(score_fn, lo, hi, X: np.ndarray, it: int, hist, exclusions, radius) -> np.ndarray:
    """Score normalised poses ``X`` (0 inside exclusion zones) and append them to the history; returns scores."""
    P = lo + X * (hi - lo)
    res = score_fn(P)
    sc = np.where(_excluded(P, exclusions, radius), 0.0, res.scores)
    for h, v in zip(hist, (X, sc, res.codes, np.full(len(X), it))):
        h.append(v)
    return sc


def _initial_design(rng, n: int, d: int, lo, hi, feasible=None, rounds: int = 64) -> np.ndarray:
    """``n`` uniform points of [0, 1]^d; with ``feasible``, uniform over the accepted region (rejection sampling;
    if that region is tiny, the remainder is filled with plain uniform points after ``rounds`` draws)."""
    if feasible is None:
        return rng.uniform(0, 1, size=(n, d))
    kept = []
    for _ in range(rounds):
        X = rng.uniform(0, 1, size=(max(4 * n, 256), d))
        kept.extend(X[np.asarray(feasible(lo + X * (hi - lo)), bool)])
        if len(kept) >= n:
            break
    kept = np.asarray(kept[:n]).reshape(-1, d)
    if len(kept) < n:
        kept = np.concatenate([kept, rng.uniform(0, 1, size=(n - len(kept), d))])
    return kept




class _Compass:
    """One compass search with pattern moves, from ``x`` (normalised) with score ``s``: ``propose(batch)`` gives a
    round's poses, ``tell(scores)`` takes their scores. A round's poses are the incumbent moved one step either
    way along one axis, in a seeded order; after a round that improved, the next round also tries, first, the
    same displacement once more (a pattern move, doubled after it succeeds, up to 4 steps) and, where moves along
    two or more axes improved, their sum (a diagonal: K's ridges run across axes, e.g. left and yaw). The
    incumbent moves to the best pose of a round that beats it; once all 2d axis moves of a step have been scored
    from one incumbent without a gain, the step halves."""

    def __init__(self, x: np.ndarray, s: float, step: np.ndarray, rng):
        self.best_x, self.best_s, self.step, self.rng = x.copy(), float(s), step.copy(), rng
        self.queue: list[int] = []
        self.tried_all = False  # a queue of all 2d moves was built from this incumbent at this step
        self.extras: list[tuple[np.ndarray, np.ndarray]] = []  # (pose, displacement) of pattern / diagonal moves
        self._round: tuple[np.ndarray, list, list] | None = None

    def propose(self, batch: int) -> np.ndarray:
        d = len(self.best_x)
        cand, disp, axis_moves = [], [], []
        for x, dx in self.extras[: max(1, batch // 2)]:
            if np.all((x >= 0.0) & (x <= 1.0)):
                cand.append(x)
                disp.append(dx)
        while len(cand) < batch:
            if not self.queue:  # (mid-round too: the moves already in this round keep the step they were made with)
                if self.tried_all:
                    self.step = self.step * 0.5
                self.queue, self.tried_all = [int(m) for m in self.rng.permutation(2 * d)], True
            m = self.queue.pop()
            dx = np.zeros(d)
            dx[m // 2] = self.step[m // 2] * (1.0 if m % 2 == 0 else -1.0)
            cand.append(np.clip(self.best_x + dx, 0.0, 1.0))
            disp.append(dx)
            axis_moves.append(len(cand) - 1)
        self._round = (np.stack(cand), disp, axis_moves)
        return self._round[0]

    def tell(self, sc: np.ndarray) -> None:
        Xn, disp, axis_moves = self._round
        j = int(np.argmax(sc))
        self.extras = []
        if sc[j] <= self.best_s:
            return
        # the same displacement again (doubled when it was itself a pattern move), then the diagonal
        dx = disp[j] * (2.0 if j not in axis_moves else 1.0)
        if np.all(np.abs(dx) <= 4.0 * self.step + 1e-12):
            self.extras.append((Xn[j] + dx, dx))
        per_axis: dict[int, tuple[float, np.ndarray]] = {}
        for i in axis_moves:
            if sc[i] > self.best_s:
                a = int(np.flatnonzero(disp[i])[0])
                if a not in per_axis or sc[i] > per_axis[a][0]:
                    per_axis[a] = (float(sc[i]), disp[i])
        if len(per_axis) >= 2:
            diag = sum(v[1] for v in per_axis.values())
            self.extras.append((self.best_x + diag, diag))
        self.best_x, self.best_s = Xn[j].copy(), float(sc[j])
        self.queue, self.tried_all = [], False


REFINE_MIN_RATIO = 0.75  # a further start scores at least this share of the best observation


def refine_starts(X: np.ndarray, S: np.ndarray, step: np.ndarray, n: int, separation: float = 2.0,
                  min_ratio: float = REFINE_MIN_RATIO) -> list[int]:
    """Indices of up to ``n`` start poses for the refinement: the best observed pose, then the next best whose
    every earlier start is at least ``separation`` first steps away along some axis (distinct modes of K) and
    that scores at least ``min_ratio`` of the best (a weaker mode only takes rounds from polishing the peak)."""
    chosen: list[int] = []
    top = float(S.max()) if len(S) else 0.0
    for i in np.argsort(-S, kind="stable"):
        if S[i] <= 0 or len(chosen) >= n or (chosen and S[i] < min_ratio * top):
            break
        if all(np.max(np.abs(X[i] - X[j]) / step) >= separation for j in chosen):
            chosen.append(int(i))
    return chosen or [int(np.argmax(S))]


def _refine(score_fn, lo, hi, hist, rounds, batch, rng, last_it, exclusions, radius, starts: int = 1,
            probe: int = 2, method: str = "compass", kappa: float = 1.96, device=None) -> None:
    """Local refinement after BO (see ``bayes_opt_search``): ``rounds`` x ``batch`` poses of compass search
    (``_Compass``); appends to the history. With ``starts`` > 1, a compass starts at each of the best distinct
    modes observed (``refine_starts``), each gets ``probe`` rounds in turn, then the one that climbed highest
    gets the remaining rounds (K is multimodal near the training-relative pose; BO's best observed mode is not
    always the highest one). ``method="trust_region"``: each start is a ``TrustRegion`` instead of a compass
    (the same schedule), its GP and greedy UCB with ``kappa`` on ``device``."""
    span = hi - lo
    step = np.array([REFINE_STEP[i] if i < 3 else 0.03 * span[i] for i in range(len(lo))]) / np.maximum(span, 1e-12)
    X, S = np.concatenate(hist[0]), np.concatenate(hist[1])
    idx = refine_starts(X, S, step, starts) if starts > 1 and rounds >= starts * probe + 1 else [int(np.argmax(S))]
    if method == "trust_region":
        from mobipi_pipeline.search.trust_region import TrustRegion

        def observations():
            return np.concatenate(hist[0]), np.concatenate(hist[1])

        compasses = [TrustRegion(X[i], S[i], step, rng, observations, kappa=kappa, device=device) for i in idx]
    else:
        compasses = [_Compass(X[i], S[i], step, rng) for i in idx]
    schedule = [c for _ in range(probe) for c in compasses] if len(compasses) > 1 else []
    r = 0
    for c in schedule:
        r += 1
        c.tell(_score_batch(score_fn, lo, hi, c.propose(batch), last_it + r, hist, exclusions, radius))
    best = max(compasses, key=lambda c: c.best_s)
    while r < rounds:
        r += 1
        best.tell(_score_batch(score_fn, lo, hi, best.propose(batch), last_it + r, hist, exclusions, radius))


def random_search(score_fn, bounds: np.ndarray, evaluations: int, seed: int, batch: int = 256) -> SearchResult:
    t0 = time.perf_counter()
    rng = np.random.default_rng([int(seed), 0x5A])
    lo, hi = bounds[:, 0], bounds[:, 1]
    P = lo + rng.uniform(0, 1, size=(evaluations, len(bounds))) * (hi - lo)
    S, C = [], []
    for i in range(0, evaluations, batch):
        r = score_fn(P[i:i + batch])
        S.append(r.scores)
        C.append(r.codes)
    S, C = np.concatenate(S), np.concatenate(C)
    best = best_index(S, C)
    return SearchResult(best_pose=P[best], best_score=float(S[best]), poses=P, scores=S, codes=C,
                        iteration=np.zeros(len(P), int), seconds=time.perf_counter() - t0, method="random")


def cma_search(score_fn, bounds: np.ndarray, evaluations: int, seed: int, popsize: int = 16,
               sigma0: float = 0.3) -> SearchResult:
    """CMA-ES (the ``cma`` package) on the normalised box, maximising K; same budget accounting as the others."""
    import cma

    t0 = time.perf_counter()
    lo, hi = bounds[:, 0], bounds[:, 1]
    d = len(bounds)
    rng = np.random.default_rng([int(seed), 0xC3A])
    es = cma.CMAEvolutionStrategy(rng.uniform(0.25, 0.75, d).tolist(), sigma0,
                                  {"bounds": [0.0, 1.0], "popsize": popsize, "seed": int(seed) + 1, "verbose": -9})
    P_all, S_all, C_all, it_all = [], [], [], []
    it = 0
    while len(S_all) < evaluations:
        X = np.asarray(es.ask())
        X = X[: evaluations - len(S_all)]
        P = lo + np.clip(X, 0, 1) * (hi - lo)
        r = score_fn(P)
        if len(X) == popsize:
            es.tell(list(X), list(-r.scores))
        P_all.extend(P)
        S_all.extend(r.scores)
        C_all.extend(r.codes)
        it_all.extend([it] * len(X))
        it += 1
    S = np.asarray(S_all)
    best = best_index(S, np.asarray(C_all))
    P_all = np.asarray(P_all)
    return SearchResult(best_pose=P_all[best], best_score=float(S[best]), poses=P_all, scores=S, codes=np.asarray(C_all),
                        iteration=np.asarray(it_all), seconds=time.perf_counter() - t0, method="cma_es")
