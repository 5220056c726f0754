"""For each cached BO history: run refine variants with the live scorer; report best K vs K_train."""
import sys, pickle, glob, numpy as np
sys.path.insert(0, "/work/main")
from pathlib import Path
from mobipi_pipeline.features.bank import FeatureBank
from mobipi_pipeline.features.dense import DenseDino
from mobipi_pipeline.features.dino_weights import load_dinov2
from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.score.renderers import SimRenderer
from mobipi_pipeline.score.kscore import PoseScorer
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.search import bayes_opt as B
from mobipi_pipeline.search.plots import pose_distance
task, work, pattern = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
variants = [(35, 15, 1), (35, 15, 3), (25, 25, 1), (25, 25, 3), (25, 25, 4)]
bank = FeatureBank.load(work / "bank.pt"); dino = DenseDino(load_dinov2(), input_size=bank.dino_input_size)
cache = {}
tot = {v: 0 for v in variants}; n = 0
for f in sorted(glob.glob(pattern)):
    d = pickle.load(open(f, "rb"))
    key = Path(f).name.split("_")[0]
    if key not in cache:
        spec = load_scene(key); occ = quick_occupancy(spec)[0]
        env = KitchenTaskEnv(spec, task, camera_names=[]); env.reset_episode(0)
        cache[key] = (spec, occ, SimRenderer(env, size=bank.dino_input_size))
    spec, occ, ren = cache[key]
    sc = PoseScorer(bank, ren, dino, occ, d["start"], spec.targets[task], floor_rect=occ.floor)
    lo, hi = d["bounds"][:, 0], d["bounds"][:, 1]
    X0 = (d["poses"] - lo) / (hi - lo)
    line = [Path(f).name, "Ktr %.3f" % d["ktrain"], "BO %.3f" % d["scores"].max()]
    n += 1
    for itmax, rounds, st in variants:
        pr = 2
        k = d["it"] <= itmax
        hist = ([X0[k]], [d["scores"][k]], [d["codes"][k]], [d["it"][k]])
        rng = np.random.default_rng([0, 0xB0])
        B._refine(sc, lo, hi, hist, rounds, 5, rng, 100, None, 0.5, starts=st, probe=pr)
        X, S = np.concatenate(hist[0]), np.concatenate(hist[1])
        b = int(np.argmax(S)); P = lo + X[b] * (hi - lo)
        pos, yaw = pose_distance(P[None, :3], d["train"])
        ok = S[b] >= d["ktrain"] - 0.01
        tot[(itmax, rounds, st)] += ok
        line.append(f"i{itmax}r{rounds}s{st}: {S[b]:.3f} {100*pos[0]:.1f}cm/{np.degrees(yaw[0]):.0f}d{'*' if ok else ''}")
    print(" | ".join(line), flush=True)
print("reach counts of", n, tot)
