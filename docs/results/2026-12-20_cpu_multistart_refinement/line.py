import sys, pickle, numpy as np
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
task, work, f = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
d = pickle.load(open(f, "rb"))
key = Path(f).name.split("_")[0]
bank = FeatureBank.load(work / "bank.pt"); dino = DenseDino(load_dinov2(), input_size=bank.dino_input_size)
spec = load_scene(key); occ = quick_occupancy(spec)[0]
env = KitchenTaskEnv(spec, task, camera_names=[]); env.reset_episode(0)
sc = PoseScorer(bank, SimRenderer(env, size=bank.dino_input_size), dino, occ, d["start"], spec.targets[task], floor_rect=occ.floor)
b = d["poses"][np.argmax(d["scores"])]; t = d["train"]
print("best", np.round(b, 3), "train", np.round(t, 3))
ts = np.linspace(0, 1, 11)
P = np.array([b + s * (t - b) for s in ts])
r = sc(P); print("interp (pos+yaw):", np.round(r.scores, 3))
# yaw-only then pos-only
P2 = np.array([[b[0], b[1], b[2] + s * (t[2] - b[2])] for s in ts]); r2 = sc(P2); print("yaw only:", np.round(r2.scores, 3), r2.codes.astype(int))
P3 = np.array([[b[0] + s * (t[0]-b[0]), b[1] + s*(t[1]-b[1]), b[2]] for s in ts]); r3 = sc(P3); print("pos only:", np.round(r3.scores, 3), r3.codes.astype(int))
for rho in (0.4, 0.6, 0.8, 1.0):
    piv = b[:2] + rho * np.array([np.cos(b[2]), np.sin(b[2])])
    for sgn in (-1, 1):
        Ps = []
        for dl in np.radians(np.arange(0, 22, 2)) * sgn:
            c, s = np.cos(dl), np.sin(dl)
            v = b[:2] - piv
            Ps.append([piv[0] + c * v[0] - s * v[1], piv[1] + s * v[0] + c * v[1], b[2] + dl])
        Ps = np.array(Ps); r = sc(Ps)
        from mobipi_pipeline.search.plots import pose_distance
        pp, yy = pose_distance(Ps, t)
        print(f"orbit rho {rho} sign {sgn}:", np.round(r.scores, 3), "closest", round(100*pp.min(),1), "cm", round(np.degrees(yy[np.argmin(pp)]),1))
