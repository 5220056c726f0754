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
TASK = "turn_on_stove"
BANK = Path("/work/main/data_lake/cpu_proxy/work/turn_on_stove-ca8b261a/bank.pt")
_bank = FeatureBank.load(BANK); _dino = DenseDino(load_dinov2(), input_size=_bank.dino_input_size)
_cache = {}
def scorer(f):
    d = pickle.load(open(f, "rb"))
    key = Path(f).name.split("_")[0]
    if key not in _cache:
        spec = load_scene(key); occ = quick_occupancy(spec)[0]
        env = KitchenTaskEnv(spec, TASK, camera_names=[]); env.reset_episode(0)
        _cache[key] = (spec, occ, SimRenderer(env, size=_bank.dino_input_size))
    spec, occ, ren = _cache[key]
    return d, PoseScorer(_bank, ren, _dino, occ, d["start"], spec.targets[TASK], floor_rect=occ.floor)
FILES = sorted(glob.glob("/tmp/diag/turn_on_stove_1000_35/*.pkl"))
