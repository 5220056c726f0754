import dataclasses, sys, json, numpy as np
from pathlib import Path
from mobipi_pipeline.benchmark.evaluation import evaluation_seeds, search_placements
from mobipi_pipeline.features.bank import FeatureBank
from mobipi_pipeline.features.dense import DenseDino
from mobipi_pipeline.features.dino_weights import load_dinov2
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.scans.occupancy import OccupancyGrid
from mobipi_pipeline.search.pipeline import SearchBudget
from mobipi_pipeline.sim.scene_spec import SceneSpec
from mobipi_pipeline.sim.tasks import training_base_pose
from mobipi_pipeline.search.plots import pose_distance
L = Path("/tmp/fresh/data_lake/smoke"); task = "close_door"
bank = FeatureBank.load(L / "dino_feature_banks/close_door/bank.pt"); dino = DenseDino(load_dinov2())
base = get_profile("smoke")
variants = {"smoke": {}, "greedy_tr": dict(search_acquisition="greedy_ucb", search_refinement="trust_region"),
            "refine10": dict(search_refine=10), "init128": dict(search_init=128)}
for name in sys.argv[2:]:
    prof = dataclasses.replace(base, **variants[name])
    for scene in sys.argv[1].split(","):
        spec = SceneSpec.load(L / f"kitchen_scenes/{scene}/spec.json")
        occ = OccupancyGrid.from_npz(L / f"occupancy_maps/{scene}/occupancy.npz")
        pl = search_placements(task, spec, occ, L / f"scene_splats/{scene}", bank, dino, ["mobipi"],
                               evaluation_seeds(task, scene, prof.eval_seeds), prof.eval_episodes, SearchBudget.of(prof),
                               render_size=112, log=lambda m: None, robot_layer=True)
        g = training_base_pose(spec, task); out = []
        for k, v in pl["mobipi"].items():
            p, y = pose_distance(np.array(v["pose"]), g); out.append((round(100 * p, 1), round(float(np.degrees(y)), 1), round(v["score"], 3), round(v["search_seconds"], 1)))
        print(name, scene, out, "within 3/3:", sum(a <= 3 and b <= 3 for a, b, _, _ in out), flush=True)
