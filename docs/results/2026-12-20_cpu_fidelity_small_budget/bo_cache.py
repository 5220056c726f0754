"""Cache BO histories (no refinement) for the fidelity_sim searches: search_seeds, start episode 0."""
import sys, pickle, time
from pathlib import Path
import numpy as np
sys.path.insert(0, "/work/main")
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

task = sys.argv[1]; bankf = Path(sys.argv[2]); scenes = sys.argv[3].split(","); NI, IT, NS = int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6])
out = Path(f"/tmp/diag/{task}_{NI}_{IT}"); out.mkdir(exist_ok=True)
bank = FeatureBank.load(bankf)
dino = DenseDino(load_dinov2(), input_size=bank.dino_input_size)
for key in scenes:
    spec = load_scene(key)
    occ = quick_occupancy(spec)[0]
    env = KitchenTaskEnv(spec, task, camera_names=[]); env.reset_episode(0)
    ren = SimRenderer(env, size=112)
    for seed in search_seeds(task, key, NS):
        f = out / f"{key}_{seed}.pkl"
        if f.exists(): continue
        start = sample_start_pose(spec, task, seed=int(seed), episode=0)
        sc = PoseScorer(bank, ren, dino, occ, start, spec.targets[task], floor_rect=occ.floor)
        bounds = pose_bounds(sc.floor, float(start[2]))
        t = time.perf_counter()
        res = bayes_opt_search(sc, bounds, NI, IT, 5, int(seed), refine=0, feasible=lambda P: sc.cheap_codes(P) == 0)
        tp = training_base_pose(spec, task)
        at = sc(tp[None])
        d = pose_distance(res.best_pose[:3], tp)
        print(key, seed, "BO best", round(res.best_score, 3), "dist", round(100 * float(d[0]), 1), "cm",
              round(float(np.degrees(d[1])), 1), "deg; K train", round(float(at.scores[0]), 3), int(at.codes[0]),
              f"{time.perf_counter() - t:.0f}s", flush=True)
        pickle.dump(dict(poses=res.poses, scores=res.scores, codes=res.codes, it=res.iteration, bounds=bounds,
                         start=start, train=tp, ktrain=float(at.scores[0]), ctrain=int(at.codes[0])), open(f, "wb"))
    env.close()
