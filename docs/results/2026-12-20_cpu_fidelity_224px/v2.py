"""Refinement variants (diagonal polls) on cached BO histories, several generators."""
import sys; sys.path.insert(0, "/tmp/diag2")
import itertools
from mobipi_pipeline.search import bayes_opt as B

class DCompass(B._Compass):
    """After all 2d axis moves of a step fail, poll the pairwise diagonals (+-e_i +-e_j) at the same step
    before halving."""
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.phase = 0  # 0 axis polls, 1 diagonal polls
        self.diag_dirs = []
        d = len(self.best_x)
        for i, j in itertools.combinations(range(d), 2):
            for si, sj in itertools.product((1, -1), repeat=2):
                v = np.zeros(d); v[i] = si; v[j] = sj; self.diag_dirs.append(v)

    def propose(self, batch):
        d = len(self.best_x)
        cand, disp, axis_moves = [], [], []
        for x, dx in self.extras[: max(1, batch // 2)]:
            if np.all((x >= 0.0) & (x <= 1.0)):
                cand.append(x); disp.append(dx)
        while len(cand) < batch:
            if not self.queue:
                if self.tried_all:
                    if self.phase == 0:
                        self.phase = 1
                        self.queue = [("d", int(m)) for m in self.rng.permutation(len(self.diag_dirs))]
                    else:
                        self.step = self.step * 0.5; self.phase = 0
                if not self.queue:
                    self.queue = [("a", int(m)) for m in self.rng.permutation(2 * d)]
                    self.phase = 0
                self.tried_all = True
            kind, m = self.queue.pop()
            if kind == "a":
                dx = np.zeros(d); dx[m // 2] = self.step[m // 2] * (1.0 if m % 2 == 0 else -1.0)
                axis_moves.append(len(cand))
            else:
                dx = self.diag_dirs[m] * self.step
            cand.append(np.clip(self.best_x + dx, 0.0, 1.0)); disp.append(dx)
        self._round = (np.stack(cand), disp, axis_moves)
        return self._round[0]

    def tell(self, sc):
        improved = float(np.max(sc)) > self.best_s
        super().tell(sc)
        if improved:
            self.phase = 0

def refine(sc, lo, hi, hist, rounds, batch, rng, last_it, cls, starts=3, probe=2):
    span = hi - lo
    step = np.array([B.REFINE_STEP[i] if i < 3 else 0.03 * span[i] for i in range(len(lo))]) / np.maximum(span, 1e-12)
    X, S = np.concatenate(hist[0]), np.concatenate(hist[1])
    idx = B.refine_starts(X, S, step, starts) if starts > 1 and rounds >= starts * probe + 1 else [int(np.argmax(S))]
    cs = [cls(X[i], S[i], step, rng) for i in idx]
    r = 0
    for c in [c for _ in range(probe) for c in cs] if len(cs) > 1 else []:
        r += 1; c.tell(B._score_batch(sc, lo, hi, c.propose(batch), last_it + r, hist, None, 0.5))
    best = max(cs, key=lambda c: c.best_s)
    while r < rounds:
        r += 1; best.tell(B._score_batch(sc, lo, hi, best.propose(batch), last_it + r, hist, None, 0.5))

VARIANTS = {"now": B._Compass, "diag": DCompass}
import numpy as np
if __name__ == "__main__":
    from common import *
    from mobipi_pipeline.search.plots import pose_distance
    names = sys.argv[1].split(","); gens = [int(g) for g in sys.argv[2].split(",")]
    tot = {(v): 0 for v in names}; n = 0
    for f in FILES:
        d, sc = scorer(f)
        lo, hi = d["bounds"][:, 0], d["bounds"][:, 1]
        X0 = (d["poses"] - lo) / (hi - lo)
        for g in gens:
            line = [Path(f).name, f"g{g}", "Ktr %.3f" % d["ktrain"]]; n += 1
            for name in names:
                hist = ([X0], [d["scores"]], [d["codes"]], [d["it"]])
                refine(sc, lo, hi, hist, 15, 5, np.random.default_rng([g, 0xB0]), 35, VARIANTS[name])
                X, S = np.concatenate(hist[0]), np.concatenate(hist[1]); b = int(np.argmax(S)); P = lo + X[b] * (hi - lo)
                pos, yaw = pose_distance(P[None, :3], d["train"]); ok = S[b] >= d["ktrain"] - 0.01; tot[name] += ok
                line.append(f"{name}: {S[b]:.3f} {100*pos[0]:.1f}cm/{np.degrees(yaw[0]):.1f}d{'*' if ok else ''}")
            print(" | ".join(line), flush=True)
    print("reach counts of", n, tot)
