import sys, dataclasses, numpy as np, torch, torch.nn.functional as F
sys.path.insert(0, "/work/main/benchmarks")
from score_landscape import grid_offsets, poses_from_offsets, peak
from mobipi_pipeline.features.bank import FeatureBank
from mobipi_pipeline.features.dense import DenseDino
from mobipi_pipeline.features.dino_weights import load_dinov2
from mobipi_pipeline.scans.quick_occupancy import quick_occupancy
from mobipi_pipeline.score.kscore import PoseScorer, ScoreConfig
from mobipi_pipeline.score.renderers import SimRenderer
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.tasks import training_base_pose
bank = FeatureBank.load("/work/main/data_lake/smoke/dino_feature_banks/close_door/bank.pt")
dino = DenseDino(load_dinov2(), input_size=112)
cfg = dataclasses.replace(ScoreConfig(), cone_half_angle_deg=180.0, use_kcol=False)
class Deg:
    def __init__(s, r, low): s.r, s.low, s.label_names = r, low, r.label_names
    def target_xy(s, n): return s.r.target_xy(n)
    def _d(s, rgb):
        if s.low is None: return rgb
        x = torch.as_tensor(rgb).float().flatten(0, 1).permute(0, 3, 1, 2)
        x = F.interpolate(F.interpolate(x, size=s.low, mode="area"), size=rgb.shape[-2], mode="bilinear", align_corners=False)
        return x.permute(0, 2, 3, 1).reshape(rgb.shape).round().clamp(0, 255).to(torch.uint8).numpy()
    def render(s, poses, labels=True):
        rgb, lab = s.r.render(poses, labels); return s._d(rgb), lab
    def render_target(s, poses, target, grid=None):
        rgb, frac, cov = s.r.render_target(poses, target, grid); return s._d(rgb), frac, cov
offsets = grid_offsets(1, 3, 3)
for key in ["test-0", "test-1"]:
    spec = load_scene(key); occ = quick_occupancy(spec)[0]
    env = KitchenTaskEnv(spec, "close_door", camera_names=[]); env.reset_episode(0)
    g = np.asarray(training_base_pose(spec, "close_door")); poses = poses_from_offsets(g, offsets)
    sim = SimRenderer(env, 112)
    for low in [None, 64, 48, 32]:
        sc = PoseScorer(bank, Deg(sim, low), dino, occ, g, spec.targets["close_door"], config=cfg, floor_rect=occ.floor)
        k = sc(poses).scores
        print(key, low, "K at pose %.3f max %.3f" % (k[len(k)//2], k.max()), flush=True)
    env.close()
