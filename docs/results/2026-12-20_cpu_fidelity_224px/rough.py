"""K's roughness near the training pose: K(train) against K at poses within +-r cm / +-r deg, per bank size."""
import sys; sys.path.insert(0, "/work/main")
import numpy as np
from pathlib import Path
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
task = "turn_on_stove"
bank = FeatureBank.load(Path(sys.argv[1])); dino = DenseDino(load_dinov2(), input_size=bank.dino_input_size)
rng = np.random.default_rng(0)
for key in ["test-0", "test-1", "test-2", "test-3", "test-4"]:
    spec = load_scene(key); occ = quick_occupancy(spec)[0]
    env = KitchenTaskEnv(spec, task, camera_names=[]); env.reset_episode(0)
    ren = SimRenderer(env, size=bank.dino_input_size)
    start = sample_start_pose(spec, task, seed=0, episode=0)
    sc = PoseScorer(bank, ren, dino, occ, start, spec.targets[task], floor_rect=occ.floor)
    tp = np.asarray(training_base_pose(spec, task), float)
    out = [key]
    k0 = float(sc(tp[None]).scores[0])
    for r in (0.005, 0.01, 0.02):
        D = rng.uniform(-1, 1, size=(24, 3)) * np.array([r, r, np.radians(100 * r)])
        s = sc(tp[None] + D).scores
        out.append(f"r={100*r:.1f}cm/deg: mean {s.mean()-k0:+.3f} max {s.max()-k0:+.3f} sd {s.std():.3f}")
    print(f"{key} K(train) {k0:.3f} | " + " | ".join(out[1:]), flush=True)
    env.close()
