"""K_id, K_place and K along the line from a test scene's training pose to each of mobipi's chosen poses there
(turn_on_microwave; the oracle profile's 112 px simulator renders; cone and K_col off).

    python k_along_the_miss.py BANK.pt test-1 LAKE/oracle/pose_optimisation_runs/test-1/turn_on_microwave/placements.json
"""
import sys, json, numpy as np
from mobipi_pipeline.features.bank import FeatureBank
from mobipi_pipeline.features.dense import DenseDino
from mobipi_pipeline.features.dino_weights import load_dinov2
from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
from mobipi_pipeline.score.kscore import PoseScorer, ScoreConfig
from mobipi_pipeline.score.renderers import SimRenderer
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose
import dataclasses
bank_path, scene, plc = sys.argv[1], sys.argv[2], sys.argv[3]
task = "turn_on_microwave"
bank = FeatureBank.load(bank_path) if hasattr(FeatureBank, "load") else None
spec = load_scene(scene)
occ = quick_occupancy(spec)[0]
env = KitchenTaskEnv(spec, task, camera_names=[]); env.reset_episode(0)
g = np.asarray(training_base_pose(spec, task), float)
cfg = dataclasses.replace(ScoreConfig(), cone_half_angle_deg=180.0, use_kcol=False)
scorer = PoseScorer(bank, SimRenderer(env, size=112), DenseDino(load_dinov2()), occ, g + [0, -1, 0], spec.targets[task], config=cfg, floor_rect=occ.seen_floor)
d = json.load(open(plc))["mobipi"]
print(scene, "training pose", np.round(g, 3))
for key, v in d.items():
    p = np.array(v["pose"])
    ts = np.linspace(0, 1, 6)
    P = g[None] + ts[:, None] * (p - g)[None]
    r = scorer(P)
    dist = 100 * np.hypot(*(p - g)[:2]); dyaw = np.degrees(p[2] - g[2])
    print(f"{key}: chosen {dist:.1f} cm {dyaw:+.1f} deg (search's K {v['score']:.3f})")
    for t, s, kid, pl in zip(ts, r.scores, r.k_id, r.placement):
        print(f"   t={t:.1f}  K {s:.3f}  K_id {kid:.3f}  K_place {pl:.3f}")
