"""Refinement variants on cached BO histories (live scorer): best K vs K(training pose)."""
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
import importlib.util
spec_ = importlib.util.spec_from_file_location("vr", "/tmp/diag/variant_refine.py"); VR = importlib.util.module_from_spec(spec_); spec_.loader.exec_module(VR)
task, bankf, pattern = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
names = sys.argv[4].split(",")
bank = FeatureBank.load(bankf); dino = DenseDino(load_dinov2(), input_size=bank.dino_input_size)
cache = {}
tot = {v: 0 for v in names}; n = 0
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
    for name in names:
        import re as _re
        m = _re.match(r"i(\d+)r(\d+)(.*)", name)
        itmax, rounds, base = (int(m.group(1)), int(m.group(2)), m.group(3) or "now") if m else (35, 15, name)
        k = d["it"] <= itmax
        hist = ([X0[k]], [d["scores"][k]], [d["codes"][k]], [d["it"][k]])
        rng = np.random.default_rng([0, 0xB0])
        VR.VARIANTS[base](sc, lo, hi, hist, rounds, 5, rng, 100, None, 0.5)
        X, S = np.concatenate(hist[0]), np.concatenate(hist[1])
        b = int(np.argmax(S)); P = lo + X[b] * (hi - lo)
        pos, yaw = pose_distance(P[None, :3], d["train"])
        ok = S[b] >= d["ktrain"] - 0.01
        tot[name] += ok
        line.append(f"{name}: {S[b]:.3f} {100*pos[0]:.1f}cm/{np.degrees(yaw[0]):.1f}d{'*' if ok else ''}")
    print(" | ".join(line), flush=True)
print("reach counts of", n, tot, VR.QSTATS)
