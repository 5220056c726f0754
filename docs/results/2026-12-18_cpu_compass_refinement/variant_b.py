"""fidelity_sim with refinement variant B: compass, first step 12 cm / 12 deg, halved after any round without a gain."""
import math, sys
import numpy as np
sys.path.insert(0, "/work/main/scripts"); sys.path.insert(0, "/work/main")
import mobipi_pipeline.search.bayes_opt as B

STEP = (0.12, 0.12, math.radians(12.0))

def _refine(score_fn, lo, hi, hist, rounds, batch, rng, last_it, exclusions, radius):
    span = hi - lo
    step = np.array([STEP[i] if i < 3 else 0.06 * span[i] for i in range(len(lo))]) / np.maximum(span, 1e-12)
    d = len(lo)
    X, S = np.concatenate(hist[0]), np.concatenate(hist[1])
    best_x, best_s = X[int(np.argmax(S))].copy(), float(S.max())
    for r in range(1, rounds + 1):
        moves = rng.permutation(2 * d)[:batch]
        Xn = np.repeat(best_x[None], len(moves), axis=0)
        for j, m in enumerate(moves):
            Xn[j, m // 2] += step[m // 2] * (1.0 if m % 2 == 0 else -1.0)
        Xn = np.clip(Xn, 0.0, 1.0)
        sc = B._score_batch(score_fn, lo, hi, Xn, last_it + r, hist, exclusions, radius)
        j = int(np.argmax(sc))
        if sc[j] > best_s:
            best_x, best_s = Xn[j].copy(), float(sc[j])
        else:
            step = step * 0.5

B._refine = _refine
import fidelity_sim
fidelity_sim.main(sys.argv[1:])
