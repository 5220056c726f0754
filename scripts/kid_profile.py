"""K_id (and, for a bank with target masks, K_place) along two cuts through a scene's training-relative pose: the
yaw turned in place, and the base moved sideways (perpendicular to its heading). Views are MuJoCo renders of the
base cameras (as in ``fidelity_sim.py``), with no cone, collision or visibility check. Shows how sharply the
score peaks at the pose the policy was trained from, and where it has other modes.

    python scripts/kid_profile.py --bank FILE.pt --task close_door --scene test-3 [--render-sizes 112 224]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from script_inputs import bank_or_exit, scenes_or_exit  # noqa: E402

YAW_DEG = (-90, -60, -30, -15, 0, 15, 30, 60, 90)
SIDE_M = (-0.5, -0.25, 0.0, 0.25, 0.5)


def main(argv=None):
    from mobipi_pipeline.features.bank import k_id
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.score.placement import k_place, placement_reference
    from mobipi_pipeline.score.renderers import SimRenderer
    from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
    from mobipi_pipeline.sim.tasks import training_base_pose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bank", required=True)
    ap.add_argument("--task", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--render-sizes", type=int, nargs="+", default=[112, 224])
    a = ap.parse_args(argv)
    bank = bank_or_exit(a.bank, a.task)
    (spec,) = scenes_or_exit([a.scene], "--scene")
    dino = DenseDino(load_dinov2())
    env = KitchenTaskEnv(spec, a.task, camera_names=[])
    env.reset_episode(0)
    g = np.asarray(training_base_pose(spec, a.task), float)
    side = np.array([-np.sin(g[2]), np.cos(g[2])])
    cuts = {"yaw offset (deg)": (YAW_DEG, np.array([[g[0], g[1], g[2] + np.radians(y)] for y in YAW_DEG])),
            "sideways offset (m)": (SIDE_M, np.array([[*(g[:2] + o * side), g[2]] for o in SIDE_M]))}
    print(f"{a.task} in {a.scene}, training-relative pose {np.round(g, 3).tolist()}, bank of {len(bank.dense)}")
    for size in a.render_sizes:
        renderer = SimRenderer(env, size=size)
        for name, (offsets, poses) in cuts.items():
            grid = None if bank.target_masks is None else bank.target_masks.shape[-1]
            rgb, _, cover = renderer.render_target(poses, env.target_label(), grid)
            rgb = np.asarray(rgb)
            tok = dino.tokens(rgb.reshape(-1, *rgb.shape[2:]), input_size=bank.dino_input_size)
            tok = tok.reshape(len(poses), rgb.shape[1], -1, bank.mean.shape[0])
            print(f"\nrender {size}^2, {name}: " + " ".join(f"{o:>6}" for o in offsets))
            for cams in ("max", "mean"):
                vals = k_id(bank, tok[:, :, 1:], cameras=cams).numpy()
                pad = " " * max(0, len(name) - 15)
                print(f"  K_id, {cams:4s} over cameras{pad}" + " ".join(f"{v:6.3f}" for v in vals))
            if cover is not None:
                place = k_place(*placement_reference(bank), cover).numpy()
                print(f"  K_place (top 5 images)   {' ' * max(0, len(name) - 15)}" + " ".join(f"{v:6.3f}" for v in place))
    env.close()


if __name__ == "__main__":
    main()
