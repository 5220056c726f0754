"""Refinement variants on the real K (sim renders, 112 px), the small budget, greedy_ucb: every scored pose is
cached per (scene, seed) under /tmp/var/cache_all, so the first variant of a search scores all 1,250 poses and a
later one only the poses where it differs (the initial design and BO phase are seeded and the same).

    python variants.py NAME test-0,test-1,test-2,test-3,test-4 nseeds=2 [first=0] [refine_method='"trust_region"']

Run with one torch thread (set below), two processes at a time (seeds [0:2] and [2:4] of each scene)."""
import sys, pickle, time, json, os
from pathlib import Path
import numpy as np
sys.path.insert(0, "/work/main")
from types import SimpleNamespace
from mobipi_pipeline.features.bank import FeatureBank
from mobipi_pipeline.features.dense import DenseDino
from mobipi_pipeline.features.dino_weights import load_dinov2
from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.score.renderers import SimRenderer
from mobipi_pipeline.score.kscore import PoseScorer
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.start_poses import sample_start_pose
from mobipi_pipeline.sim.tasks import training_base_pose
from mobipi_pipeline.seeds import search_seeds
from mobipi_pipeline.search.bayes_opt import bayes_opt_search, pose_bounds
from mobipi_pipeline.search.plots import pose_distance
import mobipi_pipeline.search.greedy_ucb as g
import mobipi_pipeline.search.trust_region as tr
import torch; torch.set_num_threads(1)

name = sys.argv[1]; scenes = sys.argv[2].split(","); overrides = dict(a.split("=") for a in sys.argv[3:])
acq = overrides.pop("acq", "greedy_ucb")
NSEEDS = int(overrides.pop("nseeds", "2")); FIRST = int(overrides.pop("first", "0"))
kw = {}
for k, v in overrides.items():
    if hasattr(g, k): setattr(g, k, eval(v))
    elif hasattr(tr, k): setattr(tr, k, eval(v))
    else: kw[k] = eval(v)
task = "turn_on_stove"
bank = FeatureBank.load(Path("/work/main/data_lake/cpu_proxy/work/turn_on_stove-ca8b261a/bank.pt"))
dino = DenseDino(load_dinov2(), input_size=bank.dino_input_size)
cache_dir = Path("/tmp/var/cache_all"); cache_dir.mkdir(exist_ok=True)
rows = []
for key in scenes:
    spec = load_scene(key)
    occ = quick_occupancy(spec)[0]
    env = KitchenTaskEnv(spec, task, camera_names=[]); env.reset_episode(0)
    ren = SimRenderer(env, size=112)
    for seed in search_seeds(task, key, NSEEDS)[FIRST:]:
        cf = cache_dir / f"{key}_{seed}.pkl"
        memo = pickle.load(open(cf, "rb")) if cf.exists() else {}
        start = sample_start_pose(spec, task, seed=int(seed), episode=0)
        sc = PoseScorer(bank, ren, dino, occ, start, spec.targets[task], floor_rect=occ.floor)
        n_new = [0]
        def score(P, sc=sc, memo=memo):
            P = np.asarray(P, float)
            keys = [p.tobytes() for p in P]
            todo = [i for i, k in enumerate(keys) if k not in memo]
            if todo:
                r = sc(P[todo]); n_new[0] += len(todo)
                for j, i in enumerate(todo):
                    memo[keys[i]] = (float(r.scores[j]), float(r.codes[j]))
            s = np.array([memo[k][0] for k in keys]); c = np.array([memo[k][1] for k in keys])
            return SimpleNamespace(scores=s, codes=c)
        bounds = pose_bounds(sc.floor, float(start[2]))
        t = time.perf_counter()
        res = bayes_opt_search(score, bounds, 1000, 35, 5, int(seed), refine=15, gp_device="cpu",
                               feasible=lambda P, sc=sc: sc.cheap_codes(P) == 0, acquisition=acq, **kw)
        tp = training_base_pose(spec, task)
        ktrain = score(tp[None]).scores[0]
        d = pose_distance(res.best_pose[:3], tp)
        bo_best = float(res.scores[res.iteration <= 35].max())
        row = dict(scene=key, seed=int(seed), best=round(res.best_score, 4), bo_best=round(bo_best, 4),
                   ktrain=round(float(ktrain), 4), reaches=bool(res.best_score >= ktrain - 0.01),
                   cm=round(100 * float(d[0]), 1), deg=round(float(np.degrees(d[1])), 1), s=round(time.perf_counter() - t))
        rows.append(row); print(name, row, flush=True)
        # keep only the initial design in the cache (the variants' own poses differ)
        init_keys = set(memo)
        pickle.dump({k: v for k, v in memo.items() if k in init_keys}, open(cf, "wb"))
    env.close()
print(name, "reaches", sum(r["reaches"] for r in rows), "of", len(rows), "median cm", np.median([r["cm"] for r in rows]))
