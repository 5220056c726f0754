import itertools
import numpy as np
from mobipi_pipeline.search import bayes_opt as B


def quad_peak(X, S, C, c, step0, h, k=40, min_pts=15, tight=False):
    """Maximiser of a weighted quadratic fitted to the k nearest valid observations around c, within c +- 2h."""
    ok = C >= 0
    if ok.sum() < min_pts:
        return None
    Xv, Sv = X[ok], S[ok]
    z = (Xv - c) / step0
    dist = np.max(np.abs(z), axis=1)
    idx = np.argsort(dist)[:k]
    if len(idx) < min_pts or dist[idx[-1]] > 3.0:
        idx = idx[dist[idx] <= 3.0]
        if len(idx) < min_pts:
            return None
    z, y = z[idx], Sv[idx]
    d = z.shape[1]
    pairs = [(i, j) for i in range(d) for j in range(i, d)]
    def feats(Z):
        return np.concatenate([np.ones((len(Z), 1)), Z] + [(Z[:, i] * Z[:, j])[:, None] for i, j in pairs], axis=1)
    A = feats(z)
    sc_ = (2.0 * np.max(h / step0)) if tight else 1.5
    w = np.exp(-0.5 * (np.max(np.abs(z), axis=1) / sc_) ** 2)
    coef, *_ = np.linalg.lstsq(A * w[:, None], y * w, rcond=None)
    g = np.linspace(-2.0, 2.0, 9)
    G = np.array(list(itertools.product(g, repeat=d))) * (h / step0)
    pred = feats(G) @ coef
    j = int(np.argmax(pred))
    if pred[j] <= coef[0] + 1e-4 or np.max(np.abs(G[j]) * step0 / np.maximum(h, 1e-12)) < 0.26:
        return None
    return np.clip(c + G[j] * step0, 0.0, 1.0)


class QCompass(B._Compass):
    def __init__(self, *a, hist=None, step0=None, tight=False, **k):
        super().__init__(*a, **k)
        self.hist, self.step0, self.tight = hist, step0, tight

    def propose(self, batch):
        X, S, C = (np.concatenate(self.hist[i]) for i in range(3))
        q = quad_peak(X, S, C, self.best_x, self.step0, self.step, tight=self.tight)
        if q is None:
            return super().propose(batch)
        cand = super().propose(batch - 1)
        Xn, disp, axis_moves = self._round
        self._round = (np.concatenate([Xn, q[None]]), disp + [q - self.best_x], axis_moves)
        return self._round[0]


def refine_generic(sc, lo, hi, hist, rounds, batch, rng, last_it, excl, radius, starts=3, probe=2, quad=False,
                   quad_probe=False, tight=False):
    span = hi - lo
    step = np.array([B.REFINE_STEP[i] if i < 3 else 0.03 * span[i] for i in range(len(lo))]) / np.maximum(span, 1e-12)
    X, S = np.concatenate(hist[0]), np.concatenate(hist[1])
    idx = B.refine_starts(X, S, step, starts) if starts > 1 and rounds >= starts * probe + 1 else [int(np.argmax(S))]
    mk = lambda i, q: (QCompass(X[i], S[i], step, rng, hist=hist, step0=step, tight=tight) if q else B._Compass(X[i], S[i], step, rng))
    compasses = [mk(i, quad and quad_probe) for i in idx]
    schedule = [c for _ in range(probe) for c in compasses] if len(compasses) > 1 else []
    r = 0
    for c in schedule:
        r += 1
        c.tell(B._score_batch(sc, lo, hi, c.propose(batch), last_it + r, hist, excl, radius))
    best = max(compasses, key=lambda c: c.best_s)
    if quad and not isinstance(best, QCompass):
        q = QCompass(best.best_x, best.best_s, step, rng, hist=hist, step0=step, tight=tight)
        q.step, q.queue, q.tried_all, q.extras = best.step, best.queue, best.tried_all, best.extras
        best = q
    while r < rounds:
        r += 1
        best.tell(B._score_batch(sc, lo, hi, best.propose(batch), last_it + r, hist, excl, radius))


VARIANTS = {
    "now": lambda *a: refine_generic(*a),
    "quad": lambda *a: refine_generic(*a, quad=True),
    "quadall": lambda *a: refine_generic(*a, quad=True, quad_probe=True),
    "p1": lambda *a: refine_generic(*a, probe=1),
    "p1quad": lambda *a: refine_generic(*a, probe=1, quad=True),
    "qtight": lambda *a: refine_generic(*a, quad=True, tight=True),
    "p1qtight": lambda *a: refine_generic(*a, probe=1, quad=True, tight=True),
}

QSTATS = {"calls": 0, "proposed": 0, "won": 0}
_orig_qp = quad_peak
def quad_peak(*a, **k):
    QSTATS["calls"] += 1
    r = _orig_qp(*a, **k)
    if r is not None:
        QSTATS["proposed"] += 1
    return r


def _random_basis(rng, d):
    A = rng.normal(size=(d, d))
    Q, R = np.linalg.qr(A)
    return Q * np.sign(np.diag(R))[None, :]


class RCompass(B._Compass):
    """The compass with its poll directions along a random orthonormal basis (in step units), new for each
    poll set (OrthoMADS-like): a ridge across axes is followed where axis moves all fail."""
    rotate_every = True

    def __init__(self, *a, axis_first=False, **k):
        super().__init__(*a, **k)
        self.basis = np.eye(len(self.best_x))
        self.axis_first = axis_first
        self.polls = 0

    def propose(self, batch):
        d = len(self.best_x)
        cand, disp, axis_moves, dirs = [], [], [], []
        for x, dx in self.extras[: max(1, batch // 2)]:
            if np.all((x >= 0.0) & (x <= 1.0)):
                cand.append(x); disp.append(dx); dirs.append(-1)
        while len(cand) < batch:
            if not self.queue:
                if self.tried_all:
                    self.step = self.step * 0.5
                self.polls += 1
                self.basis = np.eye(d) if (self.axis_first and self.polls == 1) else _random_basis(self.rng, d)
                self.queue, self.tried_all = [int(m) for m in self.rng.permutation(2 * d)], True
            m = self.queue.pop()
            dx = self.step * self.basis[:, m // 2] * (1.0 if m % 2 == 0 else -1.0)
            cand.append(np.clip(self.best_x + dx, 0.0, 1.0)); disp.append(dx); dirs.append(m // 2)
            axis_moves.append(len(cand) - 1)
        self._round = (np.stack(cand), disp, axis_moves)
        self._dirs = dirs
        return self._round[0]

    def tell(self, sc):
        Xn, disp, axis_moves = self._round
        j = int(np.argmax(sc))
        self.extras = []
        if sc[j] <= self.best_s:
            return
        dx = disp[j] * (2.0 if j not in axis_moves else 1.0)
        if np.all(np.abs(dx) <= 4.0 * np.abs(self.step) * np.sqrt(len(dx)) + 1e-12):
            self.extras.append((Xn[j] + dx, dx))
        per_dir = {}
        for i in axis_moves:
            if sc[i] > self.best_s:
                a = self._dirs[i]
                if a not in per_dir or sc[i] > per_dir[a][0]:
                    per_dir[a] = (float(sc[i]), disp[i])
        if len(per_dir) >= 2:
            diag = sum(v[1] for v in per_dir.values())
            self.extras.append((self.best_x + diag, diag))
        self.best_x, self.best_s = Xn[j].copy(), float(sc[j])
        self.queue, self.tried_all = [], False


def refine_rot(sc, lo, hi, hist, rounds, batch, rng, last_it, excl, radius, starts=3, probe=2, axis_first=False):
    span = hi - lo
    step = np.array([B.REFINE_STEP[i] if i < 3 else 0.03 * span[i] for i in range(len(lo))]) / np.maximum(span, 1e-12)
    X, S = np.concatenate(hist[0]), np.concatenate(hist[1])
    idx = B.refine_starts(X, S, step, starts) if starts > 1 and rounds >= starts * probe + 1 else [int(np.argmax(S))]
    compasses = [RCompass(X[i], S[i], step, rng, axis_first=axis_first) for i in idx]
    schedule = [c for _ in range(probe) for c in compasses] if len(compasses) > 1 else []
    r = 0
    for c in schedule:
        r += 1
        c.tell(B._score_batch(sc, lo, hi, c.propose(batch), last_it + r, hist, excl, radius))
    best = max(compasses, key=lambda c: c.best_s)
    while r < rounds:
        r += 1
        best.tell(B._score_batch(sc, lo, hi, best.propose(batch), last_it + r, hist, excl, radius))


VARIANTS["rot"] = lambda *a: refine_rot(*a)
VARIANTS["rotax"] = lambda *a: refine_rot(*a, axis_first=True)
